"""User setpoint trajectories: CSV and TOML profiles, their dwells and moves (SPEC 17.1).

Two file formats give a setpoint ``yd(t)`` [m] other than the standard one
of SPEC 6.1:

* **CSV** with a header naming the columns ``t_s`` (time [s], >= 0, strictly
  increasing) and ``y_m`` (setpoint [m]). Between rows the setpoint is
  interpolated linearly; before the first row it holds the first row's
  value, after the last row the last one. The profile lasts until the last
  row's time. Blank lines and lines starting with ``#`` are skipped; other
  columns are ignored.
* **TOML** with a ``[trajectory]`` table::

      [trajectory]
      start_m = 0.0        # setpoint at t = 0 [m]
      repeat = 2           # the segment list runs this many times (default 1)
      segments = [
        {kind = "step", to_m = 0.03},                      # jump now
        {kind = "hold", duration_s = 1.0},                 # stay
        {kind = "ramp", to_m = 0.06, duration_s = 0.5},    # constant speed
        {kind = "cycloid", to_m = 0.09, duration_s = 0.5}, # SPEC 6.1 cycloid
        {kind = "scurve", to_m = 0.03, duration_s = 0.8},  # 7th-order smooth move
      ]

  Each segment starts where the previous one ended; a repetition starts
  where the previous repetition ended. ``scurve`` is the 7th-order
  polynomial ``s(x) = 35 x^4 - 84 x^5 + 70 x^6 - 20 x^7`` (``x = tau / T``):
  velocity, acceleration and jerk are zero at both ends, so the jerk is
  bounded and continuous across joins (peak speed ``35/16 h/T``, D-T2).

The controllers preview :meth:`Profile.setpoint` exactly as they preview the
standard setpoint (vectorised over any array of times).

**Dwells** (SPEC 17.1): stretches where the setpoint is constant for at least
:data:`DWELL_MIN_S` = 0.5 s. Each dwell reached by a change of level is one
:class:`~pneumpc.experiments.trajectory.Move` for the metrics (SSE window:
0.3 s ending 0.1 s before the dwell ends, SPEC 7); see :meth:`Profile.moves`.

Errors name the file, the row (CSV: data row and file line) or the segment,
and the fix; they are :class:`~pneumpc.errors.PneumpcConfigError`.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import io
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from pneumpc.errors import PneumpcConfigError
from pneumpc.experiments.trajectory import Move

__all__ = [
    "Profile",
    "load_profile",
    "parse_profile",
    "check_trajectory",
    "file_sha256",
    "shape",
    "SEGMENT_KINDS",
    "DWELL_MIN_S",
    "MAX_DURATION_S",
    "resolve_trajectory_path",
    "standard_profile",
    "example_names",
    "EXAMPLES_DIR",
]

#: a dwell is a stretch of constant setpoint at least this long [s] (SPEC 17.1)
DWELL_MIN_S = 0.5
#: longest profile accepted [s] (one day; longer runs are not what the twin is for)
MAX_DURATION_S = 86400.0
#: TOML segment kinds and the keys each takes
SEGMENT_KINDS: dict[str, tuple[str, ...]] = {
    "hold": ("duration_s",),
    "step": ("to_m",),
    "ramp": ("to_m", "duration_s"),
    "cycloid": ("to_m", "duration_s"),
    "scurve": ("to_m", "duration_s"),
}
#: the packaged example trajectories (copies of the repository's ``trajectories/``), found by name
EXAMPLES_DIR = Path(__file__).resolve().parent.parent / "data" / "trajectories"
_SHAPES = ("hold", "step", "ramp", "cycloid", "scurve")
_TOL_T = 1e-9  # time tolerance [s]


def shape(kind: str, x: np.ndarray | float) -> np.ndarray | float:
    """Normalised displacement ``s(x)`` of a segment, ``x = tau / T`` clipped to [0, 1].

    ``hold``: 0; ``step``: 1; ``ramp``: ``x``; ``cycloid``:
    ``x - sin(2 pi x) / (2 pi)`` (SPEC 6.1); ``scurve``:
    ``35 x^4 - 84 x^5 + 70 x^6 - 20 x^7``. Every shape has ``s(0) = 0`` (but
    ``step``) and ``s(1) = 1`` (but ``hold``) and is monotone.

    Parameters
    ----------
    kind : str
        One of :data:`SEGMENT_KINDS`.
    x : numeric
        Normalised time [-].
    """
    xx = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    if kind == "hold":
        s = np.zeros_like(xx)
    elif kind == "step":
        s = np.ones_like(xx)
    elif kind == "ramp":
        s = xx
    elif kind == "cycloid":
        s = xx - np.sin(2.0 * math.pi * xx) / (2.0 * math.pi)
    elif kind == "scurve":
        s = xx**4 * (35.0 + xx * (-84.0 + xx * (70.0 - 20.0 * xx)))
    else:
        raise PneumpcConfigError(f"unknown segment kind {kind!r}; choose one of {', '.join(SEGMENT_KINDS)}")
    return float(s) if np.ndim(s) == 0 else s


@dataclass(frozen=True, eq=False)
class Profile:
    """A setpoint profile: contiguous pieces from ``t0[i]`` to ``t1[i]``, level ``y0[i]`` to ``y1[i]``.

    Attributes
    ----------
    t0, t1 : ndarray
        Start and end time of each piece [s]; ``t1[i] == t0[i+1]``; a step
        has ``t0 == t1``.
    y0, y1 : ndarray
        Setpoint at the start and end of each piece [m].
    kinds : tuple of str
        Shape of each piece (:func:`shape`); CSV rows give ``"ramp"`` pieces.
    where : tuple of str
        Where each piece came from, for error messages ("row 3 (line 4)",
        "segment 2 (kind = \\"ramp\\")").
    where0 : str
        Where the level at the start came from (CSV: row 1; TOML: ``start_m``).
    source : str
        The file the profile was read from ("" if built in memory).
    sha256 : str
        Hash of the file's bytes ("" if built in memory).
    duration_s : float
        Length of the profile [s] (the run's tracking duration).
    cycle_period_s : float
        Length of one repetition [s] (TOML ``repeat``; the whole profile for CSV).
    n_cycles : int
        Number of repetitions (1 for CSV).
    """

    t0: np.ndarray
    t1: np.ndarray
    y0: np.ndarray
    y1: np.ndarray
    kinds: tuple[str, ...]
    where: tuple[str, ...]
    where0: str = "the start"
    source: str = ""
    sha256: str = ""
    duration_s: float = 0.0
    cycle_period_s: float = 0.0
    n_cycles: int = 1

    # ------------------------------------------------------------ the setpoint
    def setpoint(self, t: np.ndarray | float) -> np.ndarray | float:
        """``yd(t)`` [m] for any array of times ``t`` [s] (held before the start and after the end)."""
        tt = np.asarray(t, dtype=np.float64)
        i = np.clip(np.searchsorted(self.t0, tt, side="right") - 1, 0, len(self.t0) - 1)
        t0, t1, y0, y1 = self.t0[i], self.t1[i], self.y0[i], self.y1[i]
        dur = t1 - t0
        x = np.where(dur > 0.0, (tt - t0) / np.where(dur > 0.0, dur, 1.0), np.where(tt >= t0, 1.0, 0.0))
        x = np.clip(x, 0.0, 1.0)
        s = np.zeros_like(x)
        for code, kind in enumerate(_SHAPES):
            sel = self._codes[i] == code
            if np.any(sel):
                s = np.where(sel, shape(kind, x), s)
        yd = y0 + (y1 - y0) * s
        # before the first piece: its start level (a step at t0 has not happened yet)
        yd = np.where(tt < self.t0[0], self.y0[0], yd)
        return float(yd) if yd.ndim == 0 else yd

    __call__ = setpoint

    @functools.cached_property
    def _codes(self) -> np.ndarray:
        return np.array([_SHAPES.index(k) for k in self.kinds], dtype=np.int64)

    # ------------------------------------------------------------ structure
    def levels(self) -> list[tuple[float, str]]:
        """Every level the setpoint passes through at a piece boundary, with where it came from
        (the extremes of a monotone piece are its ends, so these bound the whole profile)."""
        out = [(float(self.y0[0]), self.where0)]
        out += [(float(y), w) for y, w in zip(self.y1, self.where)]
        return out

    def constant_stretches(self) -> list[tuple[float, float, float]]:
        """``(start_s, end_s, level_m)`` of every stretch of constant setpoint, in order, from
        t = 0 to the end of the profile (any length; steps separate them)."""
        out: list[list[float]] = []
        if self.t0[0] > _TOL_T:
            out.append([0.0, float(self.t0[0]), float(self.y0[0])])
        for t0, t1, y0, y1, kind in zip(self.t0, self.t1, self.y0, self.y1, self.kinds):
            flat = y0 == y1 and kind != "step"
            if kind == "step":
                continue  # an instant; a level change ends the stretch (checked by level below)
            if not flat:
                continue
            if out and out[-1][2] == y0 and abs(out[-1][1] - t0) <= _TOL_T:
                out[-1][1] = float(t1)
            else:
                out.append([float(t0), float(t1), float(y0)])
        return [(a, b, y) for a, b, y in out]

    def dwells(self) -> list[tuple[float, float, float]]:
        """``(start_s, end_s, level_m)`` of every dwell: constant for at least 0.5 s (SPEC 17.1)."""
        return [s for s in self.constant_stretches() if s[1] - s[0] >= DWELL_MIN_S - _TOL_T]

    def moves(self, upto_s: float | None = None) -> list[Move]:
        """The moves the metrics score: one per dwell reached by a change of level (SPEC 7, 17.1).

        The setpoint at t = 0 is where the carriage is taken to start: a dwell
        that begins at t = 0 is the starting position, not a move. Every later
        dwell at a level other than the previous dwell's (or the start's) is the
        end of a move that starts when the previous dwell (or the initial
        constant stretch) ends: ``start_s``; ``motion_end_s`` is the dwell's
        start, ``dwell_end_s`` its end, ``from_m`` / ``to_m`` the two levels;
        kind ``"step"`` if the change is instantaneous, else ``"rise"`` or
        ``"fall"``. A dwell at the previous dwell's level (an excursion shorter
        than 0.5 s in between) is no move and gets no SSE.

        For the standard trajectory written as a profile this gives exactly
        :func:`pneumpc.experiments.trajectory.moves` (a test checks it).

        Parameters
        ----------
        upto_s : float, optional
            Only moves whose dwell ends by this time [s].
        """
        stretches = self.constant_stretches()
        if stretches and stretches[0][0] <= _TOL_T:
            anchor = stretches[0]
        else:
            anchor = (0.0, 0.0, float(self.setpoint(0.0)))
        out: list[Move] = []
        for d in self.dwells():
            if d is anchor or d[0] <= _TOL_T:
                continue
            if d[2] != anchor[2]:
                start = anchor[1]
                end = d[0]
                kind = "step" if end - start <= _TOL_T else ("rise" if d[2] > anchor[2] else "fall")
                if upto_s is None or d[1] <= upto_s + _TOL_T:
                    out.append(Move(len(out), kind, start, end if kind != "step" else start, d[1],
                                    anchor[2], d[2]))
            anchor = d
        return out

    def cycle_end_times(self) -> np.ndarray:
        """End of each working cycle [s]: each repetition of a TOML profile; a CSV profile is one cycle."""
        return self.cycle_period_s * np.arange(1, self.n_cycles + 1, dtype=np.float64)

    def check_limits(self, lo_m: float, hi_m: float, what: str, keys: str = "") -> None:
        """Raise :class:`PneumpcConfigError` naming the first row/segment outside ``[lo_m, hi_m]`` [m].

        ``what`` names the limits ("the stroke"), ``keys`` the configuration keys that set them.
        """
        for y, w in self.levels():
            if not (lo_m - 1e-12 <= y <= hi_m + 1e-12):
                raise PneumpcConfigError(
                    f"trajectory file {self.source or '(in memory)'!s}: {w}: setpoint {y:g} m lies "
                    f"outside {what} [{lo_m:g}, {hi_m:g}] m{f' ({keys})' if keys else ''}; keep "
                    f"every setpoint within it")


def standard_profile(n_patterns: int = 2, idle_s: float = 0.0) -> Profile:
    """The standard trajectory of SPEC 6.1 as a :class:`Profile` (for checks that need one
    whatever the run's setpoint, e.g. the rig's soft limits and start position, SPEC 17.2).

    Its setpoint equals :func:`pneumpc.experiments.trajectory.standard_setpoint` (bit for bit
    without idle gaps, to round-off with them) and its moves are
    :func:`~pneumpc.experiments.trajectory.moves`' (a test checks both); the runs themselves keep
    using ``standard_setpoint``.

    Parameters
    ----------
    n_patterns : int
        Cycloidal patterns (>= 0).
    idle_s : float
        Idle gap after each pattern [s].
    """
    from pneumpc.experiments.trajectory import (
        CYCLOID_DURATION_S, CYCLOID_HEIGHT_M, DWELL_S, FIRST_DWELL_END_S, STEP_HEIGHT_M, STEP_TIME_S,
        _check_idle, _check_n)

    n, idle = _check_n(n_patterns), _check_idle(idle_s)
    lo, hi = STEP_HEIGHT_M, STEP_HEIGHT_M + CYCLOID_HEIGHT_M
    segs: list[dict[str, Any]] = [
        {"kind": "hold", "duration_s": STEP_TIME_S}, {"kind": "step", "to_m": lo},
        {"kind": "hold", "duration_s": FIRST_DWELL_END_S - STEP_TIME_S}]
    for _ in range(n):
        segs += [{"kind": "cycloid", "to_m": hi, "duration_s": CYCLOID_DURATION_S},
                 {"kind": "hold", "duration_s": DWELL_S},
                 {"kind": "cycloid", "to_m": lo, "duration_s": CYCLOID_DURATION_S},
                 {"kind": "hold", "duration_s": DWELL_S + idle}]
    prof = _from_table({"trajectory": {"start_m": 0.0, "segments": segs}}, "")
    return Profile(**{**prof, "source": "the standard trajectory (SPEC 6.1)"})


def check_trajectory(profile: Profile, lo_m: float, hi_m: float,
                     soft_limits_m: Sequence[float] | None = None) -> None:
    """Check every setpoint of ``profile`` against the stroke and, if given, the rig's soft limits.

    Parameters
    ----------
    profile : Profile
        The trajectory.
    lo_m, hi_m : float
        The stroke (``params.geometry.y_min``, ``params.geometry.y_max``) [m].
    soft_limits_m : sequence of two floats, optional
        ``rig.soft_limits_m = [lo, hi]`` [m] (SPEC 17.2); the setpoint must lie inside both.

    Raises
    ------
    PneumpcConfigError
        Naming the file, the row (CSV) or segment (TOML), the value and the limits.
    """
    profile.check_limits(float(lo_m), float(hi_m), "the stroke",
                         "params.geometry.y_min .. params.geometry.y_max")
    if soft_limits_m is not None:
        lo, hi = (float(v) for v in soft_limits_m)
        profile.check_limits(lo, hi, "the soft limits", "rig.soft_limits_m")


def example_names() -> list[str]:
    """Names of the packaged example trajectories (``--trajectory NAME`` finds them)."""
    if not EXAMPLES_DIR.is_dir():
        return []
    return sorted(f.name for f in EXAMPLES_DIR.iterdir() if f.suffix in (".csv", ".toml"))


def resolve_trajectory_path(value: str | Path, base: str | Path | None = None) -> Path:
    """The absolute path of trajectory file ``value``.

    A relative path resolves against ``base`` (the folder of the file that
    names it) or, without one, the working directory. A bare name that is no
    file there (``pick-and-place`` or ``steps.csv``) names a packaged example
    (:func:`example_names`). Existence is checked when the file is read.
    """
    p = Path(value).expanduser()
    if not p.is_absolute():
        p = (Path(base) if base is not None else Path.cwd()) / p
    if p.exists() or len(Path(value).parts) != 1:
        return p.resolve()
    for cand in (str(value), f"{value}.toml", f"{value}.csv"):
        if (EXAMPLES_DIR / cand).is_file():
            return (EXAMPLES_DIR / cand).resolve()
    return p.resolve()


def file_sha256(path: str | Path) -> str:
    """SHA-256 of the file's bytes (hex); a missing file raises PneumpcConfigError."""
    return hashlib.sha256(_read_bytes(Path(path))).hexdigest()


def load_profile(path: str | Path, sha256: str | None = None) -> Profile:
    """Read and check the profile at ``path`` (``.csv`` or ``.toml``), cached by path and content.

    Parameters
    ----------
    path : path
        The file.
    sha256 : str, optional
        The content hash the caller recorded; a different file content raises
        :class:`PneumpcConfigError` (the file changed since the configuration was made).
    """
    p = Path(path)
    data = _read_bytes(p)
    h = hashlib.sha256(data).hexdigest()
    if sha256 and sha256 != h:
        raise PneumpcConfigError(
            f"trajectory file {str(p)!r} has changed since this configuration was made (recorded "
            f"sha256 {sha256[:12]}..., now {h[:12]}...); restore the file, or drop the "
            "trajectory.sha256 key to use the new content")
    return _parse_cached(str(p), h, data)


def _read_bytes(p: Path) -> bytes:
    try:
        return p.read_bytes()
    except FileNotFoundError:
        names = ", ".join(example_names())
        raise PneumpcConfigError(f"trajectory file {str(p)!r} does not exist; give the path of a "
                                 "CSV (t_s,y_m) or TOML ([trajectory]) file"
                                 + (f", or the name of an example: {names}" if names else "")) from None
    except IsADirectoryError:
        raise PneumpcConfigError(f"trajectory file {str(p)!r} is a folder, not a file") from None


_CACHE: dict[tuple[str, str], Profile] = {}


def _parse_cached(path: str, sha: str, data: bytes) -> Profile:
    """One parse per path and content in a process (configurations re-check on every change)."""
    key = (path, sha)
    if key not in _CACHE:
        if len(_CACHE) >= 64:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = parse_profile(data, path, sha)
    return _CACHE[key]


def parse_profile(data: bytes | str, source: str = "", sha256: str = "") -> Profile:
    """Parse the bytes of a CSV or TOML profile (by ``source``'s suffix; else sniffed).

    Parameters
    ----------
    data : bytes or str
        The file content.
    source : str
        The file name, for the format and the error messages.
    sha256 : str
        The content hash, recorded on the profile.
    """
    text = data.decode("utf-8-sig") if isinstance(data, bytes) else data
    suffix = Path(source).suffix.lower() if source else ""
    if suffix not in (".csv", ".toml"):
        suffix = ".toml" if "[trajectory]" in text else ".csv"
    prof = _parse_toml(text, source) if suffix == ".toml" else _parse_csv(text, source)
    return Profile(**{**prof, "source": source, "sha256": sha256})


def _err(source: str, msg: str) -> PneumpcConfigError:
    return PneumpcConfigError(f"trajectory file {source or '(in memory)'!s}: {msg}")


def _finite_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _parse_csv(text: str, source: str) -> dict[str, Any]:
    lines = [(n, ln) for n, ln in enumerate(text.splitlines(), start=1)
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise _err(source, "is empty; a CSV trajectory needs a header 't_s,y_m' and at least two rows")
    header = next(csv.reader(io.StringIO(lines[0][1])))
    names = [h.strip() for h in header]
    missing = [c for c in ("t_s", "y_m") if c not in names]
    if missing:
        raise _err(source, f"line {lines[0][0]}: the header {','.join(names)!r} lacks the column(s) "
                           f"{', '.join(missing)}; the first line must name the columns t_s,y_m "
                           "(time [s], setpoint [m])")
    it, iy = names.index("t_s"), names.index("y_m")
    ts: list[float] = []
    ys: list[float] = []
    where: list[str] = []
    for row_no, (line_no, ln) in enumerate(lines[1:], start=1):
        cells = next(csv.reader(io.StringIO(ln)))
        w = f"row {row_no} (line {line_no})"
        if len(cells) <= max(it, iy):
            raise _err(source, f"{w}: {ln.strip()!r} has {len(cells)} value(s), the header names "
                               f"{len(names)}; give t_s and y_m on every row")
        vals = []
        for col, idx in (("t_s", it), ("y_m", iy)):
            cell = cells[idx].strip()
            try:
                v = float(cell)
            except ValueError:
                raise _err(source, f"{w}: {col} = {cell!r} is not a number") from None
            if not math.isfinite(v):
                raise _err(source, f"{w}: {col} = {cell!r} is not finite (NaN or infinite); give a "
                                   "number")
            vals.append(v)
        t, y = vals
        if t < 0:
            raise _err(source, f"{w}: t_s = {t:g} s is negative; times start at 0 (the start of "
                               "tracking)")
        if ts and not t > ts[-1]:
            raise _err(source, f"{w}: t_s = {t:g} s does not increase (the previous row has "
                               f"{ts[-1]:g} s); times must be strictly increasing")
        ts.append(t)
        ys.append(y)
        where.append(w)
    if len(ts) < 2:
        raise _err(source, f"has {len(ts)} data row(s); give at least two (t_s,y_m) rows, e.g. "
                           "'0,0' and '2,0.05'")
    if ts[-1] > MAX_DURATION_S:
        raise _err(source, f"{where[-1]}: t_s = {ts[-1]:g} s exceeds the longest run, "
                           f"{MAX_DURATION_S:g} s")
    t0 = np.array(ts[:-1])
    t1 = np.array(ts[1:])
    y0 = np.array(ys[:-1])
    y1 = np.array(ys[1:])
    # piece i runs from row i+1 to row i+2 and is named by the row it ends at; the first
    # level is named by row 1 (Profile.where0)
    return dict(t0=t0, t1=t1, y0=y0, y1=y1, kinds=("ramp",) * len(t0), where=tuple(where[1:]),
                where0=where[0], duration_s=float(ts[-1]), cycle_period_s=float(ts[-1]),
                n_cycles=1)


def _parse_toml(text: str, source: str) -> dict[str, Any]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _err(source, f"is not valid TOML: {exc}") from None
    return _from_table(data, source)


def _from_table(data: dict[str, Any], source: str) -> dict[str, Any]:
    tab = data.get("trajectory")
    if not isinstance(tab, dict):
        raise _err(source, "has no [trajectory] table; write [trajectory] with start_m, repeat and "
                           "segments (docs/trajectories.md)")
    unknown = sorted(set(tab) - {"start_m", "repeat", "segments", "description"})
    if unknown:
        raise _err(source, f"[trajectory] has unknown key(s) {', '.join(unknown)}; allowed: start_m, "
                           "repeat, segments, description")
    start = tab.get("start_m", 0.0)
    if not _finite_number(start):
        raise _err(source, f"[trajectory] start_m = {start!r} must be a finite number of metres")
    repeat = tab.get("repeat", 1)
    if isinstance(repeat, bool) or not isinstance(repeat, int) or not 1 <= repeat <= 100000:
        raise _err(source, f"[trajectory] repeat = {repeat!r} must be an integer >= 1")
    segs = tab.get("segments")
    if not isinstance(segs, list) or not segs:
        raise _err(source, "[trajectory] segments must be a non-empty list, e.g. segments = "
                           "[{kind = \"step\", to_m = 0.03}, {kind = \"hold\", duration_s = 1.0}]")
    parsed: list[tuple[str, float | None, float, str]] = []  # kind, to_m, duration, where
    for n, seg in enumerate(segs, start=1):
        if not isinstance(seg, dict):
            raise _err(source, f"segment {n}: {seg!r} must be a table {{kind = ..., ...}}")
        kind = seg.get("kind")
        w = f"segment {n} (kind = {kind!r})"
        if kind not in SEGMENT_KINDS:
            raise _err(source, f"segment {n}: unknown kind {kind!r}; choose one of "
                               f"{', '.join(SEGMENT_KINDS)}")
        need = SEGMENT_KINDS[kind]
        extra = sorted(set(seg) - {"kind", *need})
        if extra:
            raise _err(source, f"{w}: unknown key(s) {', '.join(extra)}; a {kind} takes "
                               f"{', '.join(need)}" + (" (a step is instantaneous: follow it with "
                                                       "a hold)" if kind == "step" else ""))
        lack = [k for k in need if k not in seg]
        if lack:
            raise _err(source, f"{w}: missing {', '.join(lack)}; a {kind} takes {', '.join(need)}")
        to = seg.get("to_m")
        if "to_m" in need and not _finite_number(to):
            raise _err(source, f"{w}: to_m = {to!r} must be a finite number of metres")
        dur = seg.get("duration_s", 0.0)
        if "duration_s" in need:
            if not _finite_number(dur):
                raise _err(source, f"{w}: duration_s = {dur!r} must be a finite number of seconds")
            if dur < 0:
                raise _err(source, f"{w}: duration_s = {dur:g} s is negative; give a duration > 0 s")
            if dur == 0:
                raise _err(source, f"{w}: duration_s = 0 s; give a duration > 0 s"
                                   + ("" if kind == "hold" else " (or use kind = \"step\" for a jump)"))
        parsed.append((kind, None if to is None else float(to), float(dur), w))
    period = math.fsum(d for _, _, d, _ in parsed)
    if period * repeat > MAX_DURATION_S:
        raise _err(source, f"lasts {period * repeat:g} s, more than the longest run, {MAX_DURATION_S:g} s")
    if period <= 0:
        raise _err(source, "lasts 0 s (only steps); add a hold, e.g. {kind = \"hold\", duration_s = 1.0}")
    t0, t1, y0, y1, kinds, where = [], [], [], [], [], []
    y = float(start)
    for r in range(repeat):
        t = r * period
        for kind, to, dur, w in parsed:
            target = y if kind == "hold" else float(to)
            t0.append(t)
            t1.append(t + dur)
            y0.append(y)
            y1.append(target)
            kinds.append(kind)
            where.append(w)
            t += dur
            y = target
    return dict(t0=np.array(t0), t1=np.array(t1), y0=np.array(y0), y1=np.array(y1),
                kinds=tuple(kinds), where=tuple(where), where0="[trajectory] start_m",
                duration_s=float(period * repeat), cycle_period_s=float(period),
                n_cycles=int(repeat))
