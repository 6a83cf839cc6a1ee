"""Performance metrics of a closed-loop test (SPEC 7).

Every metric is a plain function of the recorded signals (numpy arrays in
SI units); :func:`compute_metrics` applies them all to one run's time
series and returns the ``metrics.json`` dictionary of SPEC 10.3. Positions
are converted to mm, pressures to kPa only in that dictionary (the key says
the unit).

The numeric rules behind the words of SPEC 7 ("settled", "settled late",
"drift", "never reached steady state") are the fields of
:class:`MetricRules`; ``docs/experiments.md`` explains each one. They can be
changed per run with ``--set metrics.KEY=VALUE``.

Rules in one place (defaults in brackets):

* **settled at sample k**: over the ``settle_samples`` [N = 10 samples =
  0.1 s] samples ``k .. k+N-1`` the measured position stays within
  ``settle_tol_m`` [1 encoder count, 3.175 um] of ``y[k]`` -- or, while
  every commanded mode of those samples is M1 (all valves closed), creeps
  slower than ``creep_speed_max_m_s`` [0.5 mm/s] (leakage creep is steady
  state with drift, not motion; it is flagged ``**`` below). The settling
  instant of a move is the first such k after the move has been *reached*.
* **reached**: between the start of the move and the end of the SSE window
  the measured position came within ``(1 - reach_fraction)`` [10 %] of the
  move's distance of its target (3 mm for the 30 mm step, 7 mm for a 70 mm
  cycloid) **and** had travelled at least ``reach_fraction`` [90 %] of that
  distance from where it was before the move (at the start of the previous
  dwell's SSE window, 0.4 s before the move starts, or at t = 0 for the
  step; the MPC previews the setpoint and may start moving early). A move that is never
  reached is a stall: SSE ``#`` (null), OS null. A carriage that already
  sits at the target because the previous move stalled did not make the
  move: also a stall (note "did not move (previous move stalled)").
* **SSE window** of a dwell: 0.3 s ending 0.1 s before the dwell ends.
  Settled at or before the window start: plain (flag ``""``). Settled inside
  the window, no later than ``late_window_s`` [0.1 s] before its end: flag
  ``*``, window narrowed to its last ``late_window_s``. Later, or never:
  flag ``#``, SSE null.
* **drift** ``**``: inside the (possibly narrowed) window every commanded
  mode is M1 (all valves closed; in DPC both pumps off too) and the
  position range (max - min) is at least ``drift_min_m`` [2 encoder counts,
  6.35 um]. ``*`` and ``**`` together give ``+``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from pneumpc.errors import PneumpcConfigError, PneumpcInputError
from pneumpc.experiments.trajectory import Move, cycle_end_times, moves

__all__ = [
    "MetricRules",
    "SSEResult",
    "rmse_mm",
    "mae_mm",
    "settle_index",
    "reach_index",
    "sse_analysis",
    "overshoots_mm",
    "start_time_s",
    "settling_time_s",
    "mode_switches",
    "replenishments",
    "energy_by_cycle_J",
    "energy_saving",
    "solve_time_stats",
    "population_std",
    "compute_metrics",
    "METRICS_KEYS",
    "VC_KEYS",
    "LONG_KEYS",
]

_EPS_T = 1e-9  # time comparison tolerance [s]

#: keys of metrics.json every run has (SPEC 10.3)
METRICS_KEYS: tuple[str, ...] = (
    "experiment", "circuit", "rmse_mm", "mae_mm", "sse_mm", "sse_flags", "msse_mm",
    "os_mm", "mos_mm", "start_time_s", "settling_time_s", "energy_J", "mode_switches",
    "solve_time_ms",
)
#: keys VC runs have in addition (SPEC 10.3)
VC_KEYS: tuple[str, ...] = ("tank_pressure_drop_kPa", "init_time_s", "init_energy_J", "replenishments")
#: keys long tests have in addition (SPEC 10.3; pneumpc writes them for every run)
LONG_KEYS: tuple[str, ...] = ("sdsse_mm", "energy_by_cycle_J")


@dataclass(frozen=True)
class MetricRules:
    """Numeric thresholds that turn the words of SPEC 7 into rules.

    Attributes
    ----------
    settle_samples : int
        N: the position "stops changing" when it stays within
        ``settle_tol_m`` of its value for N consecutive samples [samples].
    settle_tol_m : float
        Allowed deviation while "unchanged" [m]; one encoder count, so a
        reading flickering between two adjacent counts still counts as still.
    reach_fraction : float
        A move is reached once the position is within
        ``(1 - reach_fraction) * |move distance|`` of the target [-].
    late_window_s : float
        Length of the narrowed SSE window for the ``*`` flag [s].
    drift_min_m : float
        Position range within an all-closed window that counts as leakage
        drift ``**`` [m].
    creep_speed_max_m_s : float
        With all valves closed, slower motion than this still counts as
        settled (leakage creep) [m/s]; a 70 mm / 0.5 s cycloid averages
        0.14 m/s and peaks at 0.28 m/s.
    os_unsettled : {"none", "last"}
        The overshoot of a move whose dwell never settles (``#``): ``"none"``
        (the source's tables, SPEC 11.1: VTest3 has ``#`` in the same dwells
        for SSE and OS, and its MOS is the mean over the settled dwells) or
        ``"last"`` (pneumpc 0.2: measured from the dwell's last position;
        the ``rig-0.2`` and ``literal`` readings keep it, D-K6).
    """

    settle_samples: int = 10
    settle_tol_m: float = 3.175e-6
    reach_fraction: float = 0.9
    late_window_s: float = 0.1
    drift_min_m: float = 6.35e-6
    creep_speed_max_m_s: float = 0.5e-3
    os_unsettled: str = "none"

    def __post_init__(self) -> None:
        if self.os_unsettled not in ("none", "last"):
            raise PneumpcConfigError(
                f"metrics.os_unsettled = {self.os_unsettled!r} is not allowed: use 'none' (no "
                "overshoot where a dwell never settles, as the source's tables) or 'last'")
        n = self.settle_samples
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise PneumpcConfigError(
                f"metrics.settle_samples = {n!r} is not allowed: it must be an integer >= 2"
            )
        for name, lo, hi in (
            ("settle_tol_m", 0.0, 1e-2),
            ("reach_fraction", 0.0, 1.0),
            ("late_window_s", 0.0, 0.3),
            ("drift_min_m", 0.0, 1e-2),
            ("creep_speed_max_m_s", 0.0, 1.0),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo < v <= hi):
                raise PneumpcConfigError(
                    f"metrics.{name} = {v!r} is not allowed: it must be a number in ({lo}, {hi}]"
                )


@dataclass(frozen=True)
class SSEResult:
    """Steady-state error of one dwell (SPEC 7).

    Attributes
    ----------
    value_mm : float or None
        Mean of ``yd - y`` over the evaluation window [mm]; None for ``#``.
    flag : str
        ``""``, ``"*"``, ``"**"``, ``"+"`` or ``"#"``.
    window_s : tuple of float
        Evaluation window actually used [s] (narrowed for ``*`` and ``+``).
    settled_s : float or None
        Settling instant of the move [s]; None if it never settled.
    note : str
        Why the flag was given, in words ("stalled", "never settled", ...).
    reached : bool
        False for a stalled move (never reached, or did not move at all).
    """

    value_mm: float | None
    flag: str
    window_s: tuple[float, float]
    settled_s: float | None
    note: str
    reached: bool = True


# --------------------------------------------------------------------------
# elementary metrics
# --------------------------------------------------------------------------


def rmse_mm(y: np.ndarray, yd: np.ndarray) -> float:
    """Root-mean-square of ``y - yd`` over the whole test [mm] (SPEC 7).

    Parameters
    ----------
    y, yd : array
        Measured and desired position [m].
    """
    e = np.asarray(y, float) - np.asarray(yd, float)
    return float(np.sqrt(np.mean(e**2)) * 1e3)


def mae_mm(y: np.ndarray, yd: np.ndarray) -> float:
    """Mean absolute value of ``y - yd`` over the whole test [mm] (SPEC 7)."""
    e = np.asarray(y, float) - np.asarray(yd, float)
    return float(np.mean(np.abs(e)) * 1e3)


def population_std(values: Sequence[float | None]) -> float | None:
    """Population standard deviation (ddof = 0) of the non-null values; None if none."""
    v = np.array([x for x in values if x is not None], dtype=float)
    return float(np.std(v)) if v.size else None


def settle_index(y: np.ndarray, start: int, last: int, rules: MetricRules,
                 mode: np.ndarray | None = None, Ts: float = 0.01) -> int | None:
    """First sample k in ``[start, last - N + 1]`` at which the position stops changing.

    "Stops changing": ``|y[i] - y[k]| <= rules.settle_tol_m`` for
    ``i = k .. k + N - 1`` with ``N = rules.settle_samples``, all within
    ``[start, last]`` (inclusive indices). When ``mode`` is given, a window
    in which every mode is M1 also counts if
    ``|y[i] - y[k]| <= rules.creep_speed_max_m_s * N * Ts`` (leakage creep).

    Returns
    -------
    int or None
        The index k, or None if the position never stays still that long.
    """
    n = rules.settle_samples
    start = max(int(start), 0)
    last = min(int(last), len(y) - 1)
    if last - start + 1 < n:
        return None
    seg = np.asarray(y[start : last + 1], dtype=float)
    win = sliding_window_view(seg, n)
    dev = np.max(np.abs(win - win[:, :1]), axis=1)
    ok = dev <= rules.settle_tol_m * (1.0 + 1e-9) + 1e-12
    if mode is not None:
        closed = np.all(sliding_window_view(np.asarray(mode[start : last + 1]) == 1, n), axis=1)
        ok |= closed & (dev <= rules.creep_speed_max_m_s * n * Ts)
    idx = np.flatnonzero(ok)
    return int(start + idx[0]) if idx.size else None


def reach_index(y: np.ndarray, start: int, last: int, move: Move, rules: MetricRules,
                ref: int | None = None) -> int | None:
    """First sample in ``[start, last]`` where the move counts as reached (see module doc).

    Reached needs real travel: at sample k the position is within
    ``(1 - reach_fraction) * |distance|`` of the target **and** has covered
    at least ``reach_fraction * |distance|`` in the direction of travel from
    where the carriage was before the move began: ``y[ref]``, by default
    ``y[start - 1]``. :func:`sse_analysis` takes ``ref`` at the start of the
    previous dwell's SSE window (0.4 s before the move starts; sample 0 for
    the step), because the MPC sees the setpoint ahead and may start moving
    up to ``Np`` samples early. A carriage that already sits at the target
    because the previous move stalled has not made this move.
    """
    seg = np.asarray(y[start : last + 1], dtype=float)
    if seg.size == 0:
        return None
    dist = abs(move.to_m - move.from_m)
    band = (1.0 - rules.reach_fraction) * dist
    near = np.abs(seg - move.to_m) <= band
    y_from = float(y[max(int(start) - 1, 0) if ref is None else int(ref)])
    travelled = move.direction * (seg - y_from) >= rules.reach_fraction * dist * (1.0 - 1e-9)
    ok = np.flatnonzero(near & travelled)
    return int(start + ok[0]) if ok.size else None


def _did_not_move(y: np.ndarray, ref: int, move: Move, rules: MetricRules) -> bool:
    """True if the carriage was already within the reach band of the target before the move."""
    band = (1.0 - rules.reach_fraction) * abs(move.to_m - move.from_m)
    return abs(float(y[int(ref)]) - move.to_m) <= band


def _ref_index(t: np.ndarray, move_list: Sequence[Move], j: int) -> int:
    """Sample where the carriage is "before" move j: the start of the previous SSE window."""
    if j == 0:
        return 0
    return min(_idx_at_or_after(t, move_list[j - 1].sse_window[0]), len(t) - 1)


def _idx_at_or_after(t: np.ndarray, time: float) -> int:
    return int(np.searchsorted(t, time - _EPS_T, side="left"))


def _idx_at_or_before(t: np.ndarray, time: float) -> int:
    return int(np.searchsorted(t, time + _EPS_T, side="right")) - 1


def sse_analysis(
    t: np.ndarray,
    y: np.ndarray,
    yd: np.ndarray,
    mode: np.ndarray,
    move_list: Sequence[Move],
    rules: MetricRules = MetricRules(),
) -> list[SSEResult]:
    """SSE_j of every dwell whose window lies inside the record, with flags (SPEC 7).

    Parameters
    ----------
    t : array
        Sample times [s], increasing.
    y, yd : array
        Measured and desired position [m].
    mode : array of int
        Commanded mode 1..5 at each sample.
    move_list : sequence of Move
        The moves of the setpoint (:func:`pneumpc.experiments.trajectory.moves`).
    rules : MetricRules
        Thresholds.

    Returns
    -------
    list of SSEResult
        One per move whose SSE window ends within the record.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    yd = np.asarray(yd, float)
    mode = np.asarray(mode)
    Ts = _nominal_Ts(t)
    out: list[SSEResult] = []
    for j, mv in enumerate(move_list):
        ws, we = mv.sse_window
        if we > t[-1] + _EPS_T:
            break
        i0 = _idx_at_or_after(t, mv.start_s)
        iw0 = _idx_at_or_after(t, ws)
        iw1 = _idx_at_or_before(t, we)
        ref = _ref_index(t, move_list, j)
        r = reach_index(y, i0, iw1, mv, rules, ref)
        if r is None:
            note = ("stalled: did not move (previous move stalled)"
                    if _did_not_move(y, ref, mv, rules) else "stalled: the move was never reached")
            out.append(SSEResult(None, "#", (ws, we), None, note, reached=False))
            continue
        s = settle_index(y, r, iw1, rules, mode, Ts)
        if s is None:
            out.append(SSEResult(None, "#", (ws, we), None, "never settled before the window ended"))
            continue
        ts = float(t[s])
        late = ts > ws + _EPS_T
        if late and ts > we - rules.late_window_s + _EPS_T:
            out.append(SSEResult(None, "#", (ws, we), ts, "settled too late for the narrowed window"))
            continue
        if late:
            ws_eval = we - rules.late_window_s
            iw0 = _idx_at_or_after(t, ws_eval)
        else:
            ws_eval = ws
        sl = slice(iw0, iw1 + 1)
        value = float(np.mean(yd[sl] - y[sl]) * 1e3)
        all_closed = bool(np.all(mode[sl] == 1))
        drift = all_closed and float(np.ptp(y[sl])) >= rules.drift_min_m * (1.0 - 1e-9)
        if late and drift:
            flag, note = "+", "settled late and drifted with all valves closed"
        elif late:
            flag, note = "*", "settled late: window narrowed"
        elif drift:
            flag, note = "**", "leakage drift with all valves closed"
        else:
            flag, note = "", ""
        out.append(SSEResult(value, flag, (ws_eval, we), ts, note))
    return out


def overshoots_mm(
    t: np.ndarray, y: np.ndarray, move_list: Sequence[Move], sse: Sequence[SSEResult],
    unsettled: str = "last",
) -> list[float | None]:
    """OS_j: peak excursion beyond the settled position, in the direction of travel [mm].

    For move j the peak is taken from its start to the end of its dwell;
    the settled position is the mean measured position over the SSE
    evaluation window. When the dwell has no SSE (``#``, never settled) there
    is no settled position: with ``unsettled = "none"`` (the source's tables)
    the overshoot is None, with ``"last"`` it is measured from the last
    position of the dwell. OS_j >= 0. A stalled move (never reached, or did
    not move) has no overshoot: None (null), like its SSE.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    out: list[float | None] = []
    for mv, s in zip(move_list, sse):
        if not s.reached:
            out.append(None)
            continue
        i0 = _idx_at_or_after(t, mv.start_s)
        i1 = _idx_at_or_before(t, mv.dwell_end_s)
        if s.value_mm is None and unsettled == "none":
            out.append(None)
            continue
        if s.value_mm is not None:
            w0 = _idx_at_or_after(t, s.window_s[0])
            w1 = _idx_at_or_before(t, s.window_s[1])
            y_ss = float(np.mean(y[w0 : w1 + 1]))
        else:
            y_ss = float(y[i1])
        peak = float(np.max(mv.direction * (y[i0 : i1 + 1] - y_ss)))
        out.append(peak * 1e3 if peak > 1e-12 else 0.0)  # no -0.0 or round-off "overshoot"
    return out


def start_time_s(t: np.ndarray, mode: np.ndarray, until_s: float) -> float | None:
    """First time the commanded mode leaves M1 before ``until_s`` [s] (SPEC 7); None if never."""
    t = np.asarray(t, float)
    idx = np.flatnonzero((np.asarray(mode) != 1) & (t < until_s - _EPS_T))
    return float(t[idx[0]]) if idx.size else None


def settling_time_s(
    t: np.ndarray, y: np.ndarray, mode: np.ndarray, move: Move, rules: MetricRules = MetricRules()
) -> float | None:
    """From the start time until the position first stops changing after the first step [s].

    The position must first reach the step (see :class:`MetricRules`), then
    stay unchanged for ``settle_samples`` samples, all before the first
    dwell ends. None if the controller never started or the step never
    settled.
    """
    t = np.asarray(t, float)
    start = start_time_s(t, mode, move.dwell_end_s)
    if start is None:
        return None
    i0 = _idx_at_or_after(t, start)
    i1 = _idx_at_or_before(t, move.dwell_end_s)
    r = reach_index(np.asarray(y, float), i0, i1, move, rules, ref=0)
    if r is None:
        return None
    Ts = _nominal_Ts(t)
    s = settle_index(np.asarray(y, float), r, i1, rules, np.asarray(mode), Ts)
    return None if s is None else float(t[s] - start)


def mode_switches(mode: np.ndarray) -> int:
    """Number of samples at which the commanded mode differs from the previous one."""
    m = np.asarray(mode)
    return int(np.count_nonzero(m[1:] != m[:-1])) if m.size > 1 else 0


def replenishments(
    t: np.ndarray, pump_on: np.ndarray, e_pump: np.ndarray, Ts: float
) -> list[dict[str, float]]:
    """Tank replenishments during tracking (VC), from the runs of ``pump_on == 1``.

    Each run of consecutive "on" samples is one replenishment:

    * ``start_s``: time of its first "on" sample [s];
    * ``duration_s``: number of "on" samples times ``Ts`` [s];
    * ``energy_J``: increase of the cumulative pump energy from the sample
      before the run to the sample before the next run (or the end), so
      the motor's spin-down after switch-off is included [J].

    Parameters
    ----------
    t : array
        Sample times [s].
    pump_on : array of 0/1
        Pump switch S_p at each sample.
    e_pump : array
        Cumulative pump energy [J].
    Ts : float
        Sample period [s].
    """
    on = np.asarray(pump_on).astype(bool)
    e = np.asarray(e_pump, float)
    if on.size == 0:
        return []
    d = np.diff(np.concatenate([[False], on, [False]]).astype(np.int8))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)  # exclusive
    out = []
    for j, (a, b) in enumerate(zip(starts, ends)):
        nxt = starts[j + 1] - 1 if j + 1 < len(starts) else len(e) - 1
        before = e[a - 1] if a > 0 else 0.0
        out.append(
            {
                "start_s": float(t[a]),
                "duration_s": float(round((b - a) * Ts, 9)),
                "energy_J": float(e[nxt] - before),
            }
        )
    return out


def energy_by_cycle_J(
    t: np.ndarray, e_system: np.ndarray, n_patterns: int, offset_J: float = 0.0,
    idle_s: float = 0.0, ends_s: Sequence[float] | None = None,
) -> list[float]:
    """Cumulative system energy after each completed working cycle [J].

    Cycle i ends at ``1.5 + 3 i`` s, or ``1.5 + i (3 + idle_s)`` s with idle
    gaps (a cycle is a pattern and the gap after it, SPEC 9); the value is
    the cumulative energy at the last sample not after that instant, plus
    ``offset_J`` (the VC tank pre-charge). Cycles that end after the record
    are left out. ``ends_s`` [s], if given, are the cycle ends instead (a user
    profile's repetitions, SPEC 17.1).
    """
    t = np.asarray(t, float)
    e = np.asarray(e_system, float)
    out = []
    for tc in (cycle_end_times(n_patterns, idle_s) if ends_s is None else ends_s):
        if tc > t[-1] + _EPS_T:
            break
        out.append(float(e[_idx_at_or_before(t, tc)] + offset_J))
    return out


def energy_saving(e_dpc: Sequence[float], e_vc: Sequence[float]) -> list[float]:
    """Saving of DPC over VC, ``1 - E_DPC / E_VC`` per cycle [-] (SPEC 6.3)."""
    n = min(len(e_dpc), len(e_vc))
    return [1.0 - float(e_dpc[i]) / float(e_vc[i]) if e_vc[i] > 0 else math.nan for i in range(n)]


def solve_time_stats(solve_ms: np.ndarray) -> dict[str, float | None]:
    """Median, 99th percentile, mean and maximum of the controller solve time [ms]."""
    s = np.asarray(solve_ms, float)
    s = s[np.isfinite(s)]
    if s.size == 0:
        return {"median": None, "p99": None, "max": None, "mean": None}
    return {
        "median": float(np.median(s)),
        "p99": float(np.percentile(s, 99)),
        "max": float(np.max(s)),
        "mean": float(np.mean(s)),
    }


# --------------------------------------------------------------------------
# all metrics of one run
# --------------------------------------------------------------------------

_REQUIRED_COLUMNS = ("t_s", "yd_m", "y_m", "mode", "e_pump_J", "e_valve_J", "e_system_J")


def _col(data: Any, name: str) -> np.ndarray:
    try:
        return np.asarray(data[name])
    except KeyError:
        raise PneumpcInputError(f"time series has no column {name!r}") from None


def compute_metrics(
    data: Any,
    *,
    experiment: str,
    circuit: str,
    n_patterns: int,
    init_time_s: float = 0.0,
    init_energy_J: float = 0.0,
    init_in_totals: bool = False,
    upto_cycles: int | None = None,
    rules: MetricRules = MetricRules(),
    Ts: float | None = None,
    idle_s: float = 0.0,
    profile: Any = None,
) -> dict[str, Any]:
    """Every metric of SPEC 7 for one run, keyed as ``metrics.json`` (SPEC 10.3).

    Parameters
    ----------
    data : pandas.DataFrame or mapping of arrays
        The run's time series with the closed loop's columns (``t_s``,
        ``yd_m``, ``y_m``, ``mode``, ``e_*_J``, ``pt_Pa``, ``pump_on``,
        ``solve_ms``), tracking only, ``t_s`` from 0.
    experiment : str
        Experiment name.
    circuit : str
        ``"DPC"`` or ``"VC"``.
    n_patterns : int
        Cycloidal patterns of the setpoint.
    init_time_s, init_energy_J : float
        VC tank pre-charge time [s] and energy [J] (0 for DPC).
    init_in_totals : bool
        Add the pre-charge energy to the pump and system totals (the short
        VC tests do; the long test reports it separately).
    upto_cycles : int, optional
        Evaluate only the first ``upto_cycles`` working cycles (used to
        compare VC-long with DPC-long over 29 cycles).
    rules : MetricRules
        Thresholds of the flags.
    Ts : float, optional
        Nominal sample period [s] (the runner passes ``params.timing.Ts``);
        by default the median sample spacing, rounded to 1 ns.
    idle_s : float
        Idle gap after each pattern [s] (SPEC 9; the run's ``idle_s`` key):
        the moves, their SSE windows and the cycle ends follow the gaps.
    profile : Profile, optional
        A user setpoint profile (``trajectory.file``, SPEC 17.1;
        :class:`pneumpc.experiments.profile.Profile`): the moves and SSE
        windows are its dwells' (:meth:`~pneumpc.experiments.profile.Profile.moves`),
        the working cycles its repetitions (a CSV profile is one cycle), and
        ``n_patterns`` / ``idle_s`` are not used; metrics.json gets a
        ``trajectory`` entry (file, hash, dwells, cycles).

    Returns
    -------
    dict
        JSON-ready metrics; the SPEC 10.3 keys plus extras (``sse_notes``,
        ``stalled``, ``switches_per_s``, ...).
    """
    circuit = str(circuit).upper()
    t = _col(data, "t_s").astype(float)
    if t.size < 2:
        raise PneumpcInputError("time series has fewer than two samples; nothing to evaluate")
    ends = None if profile is None else [float(x) for x in profile.cycle_end_times()]
    if profile is not None:
        n_patterns = len(ends)
    n_cycles = n_patterns
    if upto_cycles is not None:
        n_cycles = min(int(upto_cycles), n_patterns)
        if profile is not None:
            ends = ends[:n_cycles]
            first = profile.moves()
            keep = (t <= ends[-1] + _EPS_T if n_cycles > 0
                    else t <= (first[0].dwell_end_s if first else 0.0) + _EPS_T)
        else:
            keep = (t <= cycle_end_times(n_cycles, idle_s)[-1] + _EPS_T if n_cycles > 0
                    else t <= 1.5 + _EPS_T)
        data = {c: _col(data, c)[keep] for c in _columns(data)}
        t = t[keep]
    y = _col(data, "y_m").astype(float)
    yd = _col(data, "yd_m").astype(float)
    mode = _col(data, "mode").astype(int)
    Ts = _nominal_Ts(t) if Ts is None else float(Ts)
    mv = moves(n_cycles, idle_s) if profile is None else profile.moves()  # SSE: windows in the record
    if profile is not None and upto_cycles is not None:
        # the moves whose dwell ends inside the first n_cycles: the ones SSE can score there (a
        # dwell that runs on into the next repetition's opening hold goes with the next cycle)
        mv = [m for m in mv if n_cycles > 0 and m.dwell_end_s <= ends[-1] + _EPS_T]
    sse = sse_analysis(t, y, yd, mode, mv, rules)
    os_ = overshoots_mm(t, y, mv, sse, rules.os_unsettled)
    values = [s.value_mm for s in sse]
    finite = [abs(v) for v in values if v is not None]
    os_values = [abs(v) for v in os_ if v is not None]
    e_pump = _col(data, "e_pump_J").astype(float)
    e_valve = _col(data, "e_valve_J").astype(float)
    e_sys = _col(data, "e_system_J").astype(float)
    extra_init = float(init_energy_J) if (circuit == "VC" and init_in_totals) else 0.0
    switches = mode_switches(mode)
    duration = float(round((t.size - 1) * Ts, 9))  # t[0] .. t[-1]: 7.5 s for 751 samples
    cols = _columns(data)
    solve = _col(data, "solve_ms").astype(float) if "solve_ms" in cols else np.array([])
    fallback = np.asarray(_col(data, "fallback"), dtype=str) if "fallback" in cols else np.full(solve.size, "")
    n_fallback = int(np.count_nonzero(fallback != ""))
    solve = solve[fallback == ""] if solve.size == fallback.size else solve  # solved samples only
    out: dict[str, Any] = {
        "experiment": experiment,
        "circuit": circuit,
        "rmse_mm": rmse_mm(y, yd),
        "mae_mm": mae_mm(y, yd),
        "sse_mm": values,
        "sse_flags": [s.flag for s in sse],
        "msse_mm": float(np.mean(finite)) if finite else None,
        "os_mm": os_,
        "mos_mm": float(np.mean(os_values)) if os_values else None,
        # the first move: the step (SPEC 7), or a profile's first move (none: the whole run)
        "start_time_s": start_time_s(t, mode, mv[0].dwell_end_s if mv else float(t[-1]) + Ts),
        "settling_time_s": settling_time_s(t, y, mode, mv[0], rules) if mv else None,
        "energy_J": {
            "pump": float(e_pump[-1]) + extra_init,
            "valve": float(e_valve[-1]),
            "system": float(e_sys[-1]) + extra_init,
        },
        "mode_switches": switches,
        "solve_time_ms": solve_time_stats(solve),
        "sdsse_mm": population_std(values),
        "energy_by_cycle_J": energy_by_cycle_J(
            t, e_sys, n_cycles, float(init_energy_J) if circuit == "VC" else 0.0, idle_s, ends
        ),
        # extras
        "switches_per_s": switches / duration,
        "fallbacks": n_fallback,
        "duration_s": duration,
        "n_patterns": n_cycles,
        "idle_s": float(idle_s),
        "sse_notes": [s.note for s in sse],
        "sse_windows_s": [list(s.window_s) for s in sse],
        "settled_at_s": [s.settled_s for s in sse],
        "stalled": any(not s.reached for s in sse),
        "energy_tracking_J": {
            "pump": float(e_pump[-1]),
            "valve": float(e_valve[-1]),
            "system": float(e_sys[-1]),
        },
        "init_in_totals": bool(init_in_totals and circuit == "VC"),
        "metric_rules": {
            "settle_samples": rules.settle_samples,
            "settle_tol_m": rules.settle_tol_m,
            "reach_fraction": rules.reach_fraction,
            "late_window_s": rules.late_window_s,
            "drift_min_m": rules.drift_min_m,
            "creep_speed_max_m_s": rules.creep_speed_max_m_s,
        },
    }
    if profile is not None:  # SPEC 17.1: what the dwells and cycles were
        out["trajectory"] = {
            "file": profile.source, "sha256": profile.sha256, "duration_s": profile.duration_s,
            "cycles": int(profile.n_cycles), "cycle_period_s": profile.cycle_period_s,
            "dwells_s": [[a, b] for a, b, _ in profile.dwells()],
            "moves": [{"kind": m.kind, "start_s": m.start_s, "motion_end_s": m.motion_end_s,
                       "dwell_end_s": m.dwell_end_s, "from_m": m.from_m, "to_m": m.to_m} for m in mv],
        }
    if circuit == "VC":
        pt = _col(data, "pt_Pa").astype(float)
        pump_on = _col(data, "pump_on").astype(int)
        out["tank_pressure_drop_kPa"] = float(pt[0] - pt[-1]) / 1e3
        out["tank_pressure_min_kPa"] = float(np.nanmin(pt)) / 1e3
        out["init_time_s"] = float(init_time_s)
        out["init_energy_J"] = float(init_energy_J)
        out["replenishments"] = replenishments(t, pump_on, e_pump, Ts)
    return out


def _nominal_Ts(t: np.ndarray) -> float:
    """Median sample spacing rounded to 1 ns (removes the float noise of ``k * Ts`` times)."""
    return float(round(float(np.median(np.diff(t))), 9)) if t.size > 1 else 0.01


def _columns(data: Any) -> list[str]:
    if hasattr(data, "columns"):
        return list(data.columns)
    if isinstance(data, Mapping):
        return list(data.keys())
    raise PneumpcInputError("time series must be a DataFrame or a mapping of columns")
