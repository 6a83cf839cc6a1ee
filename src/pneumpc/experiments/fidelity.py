"""The rig's facts (SPEC 11) and how a set of runs is scored against them.

:data:`RIG` holds the published rig outcomes the product may calibrate
against; :func:`score_facts` checks a set of runs (one per published test,
each its metrics.json content and, where a fact needs it, its time series)
and returns one :class:`Fact` per statement of SPEC 11, met or not, with the
measured value beside the rig's. The fidelity study (``studies/fidelity.toml``,
``pneumpc study fidelity DIR``) and the reproduction report use it.

The tolerance of every fact is written beside it (``FACT_RULES``); those of
the issue's acceptance criteria (PTest1 / VTest1 within 1.5x, VTest1 energy
within 10 %, PTest5 at most half of PTest3's energy, at most two unsettled
dwells) are the issue's, the others are pneumpc's reading of the source's
words ("first left M1 at 0.16 s": within one sample either way of the
delay-free comparison, i.e. +-0.02 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

__all__ = ["RIG", "Fact", "score_facts", "SHORT_TESTS", "LONG_TESTS", "PUBLISHED", "ACCEPTANCE",
           "Cell", "CELL_RULES", "score_cells", "twin_value", "PublishedRow", "published_rows",
           "count_cells", "PUBLISHED_COLUMNS", "median_metrics"]

SHORT_TESTS = tuple(f"PTest{i}" for i in range(1, 7)) + tuple(f"VTest{i}" for i in range(1, 7))
LONG_TESTS = ("DPC-long", "VC-long")
#: every published test (SPEC 6.2, 6.3): the 14 whose moves the rig made
PUBLISHED = SHORT_TESTS + LONG_TESTS

#: SPEC 11: the rig's measured rows
RIG: Mapping[str, Mapping[str, float]] = {
    "PTest1": {"rmse_mm": 5.24, "mae_mm": 2.08, "msse_mm": 0.49, "mos_mm": 2.37, "energy_J": 63.13},
    "VTest1": {"rmse_mm": 2.17, "mae_mm": 1.48, "msse_mm": 1.04, "mos_mm": 1.06, "energy_J": 416.89},
}
#: SPEC 11: first departure from M1 (time [s], mode)
RIG_START = {"PTest4": (0.16, 3), "PTest5": (0.22, 2), "PTest6": (0.22, 2)}
START_TOL_S = 0.02
PTEST4_P_MIN_KPA = 260.0     # both chambers above it during 3.5-4.5 s


@dataclass(frozen=True)
class Fact:
    """One SPEC 11 statement checked on a set of runs.

    Attributes
    ----------
    key : str
        Short identifier (``"moves"``, ``"PTest1.rmse_mm"``, ...).
    text : str
        The statement and its tolerance.
    rig : str
        What the rig did.
    twin : str
        What the runs did.
    met : bool or None
        None when the runs needed are missing.
    acceptance : bool
        One of the issue's acceptance criteria (the fidelity study ranks by these first).
    """

    key: str
    text: str
    rig: str
    twin: str
    met: bool | None

    @property
    def acceptance(self) -> bool:
        return self.key in ACCEPTANCE


#: the facts the default configuration must meet (issue 9, "Done when")
ACCEPTANCE = frozenset({"moves", "unsettled", "PTest1.rmse_mm", "PTest1.msse_mm", "PTest1.energy_J",
                        "VTest1.rmse_mm", "VTest1.msse_mm", "VTest1.energy_J", "energy_terms"})


def _f(v: Any, spec: str = ".2f") -> str:
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _within(v: float | None, ref: float, factor: float) -> bool | None:
    if v is None or not math.isfinite(v):
        return False
    return ref / factor <= v <= ref * factor


def _first_move(ts: Any) -> tuple[float, int] | None:
    if ts is None:
        return None
    modes = np.asarray(ts["mode"])
    t = np.asarray(ts["t_s"])
    nz = np.flatnonzero(modes != 1)
    return (float(t[nz[0]]), int(modes[nz[0]])) if nz.size else None


def score_facts(metrics: Mapping[str, Mapping[str, Any]],
                timeseries: Mapping[str, Any] | None = None) -> list[Fact]:
    """Check SPEC 11 on runs named by experiment.

    Parameters
    ----------
    metrics : mapping
        Experiment name -> its metrics.json content (at least the published tests
        present are used; missing ones make their facts ``met = None``).
    timeseries : mapping, optional
        Experiment name -> its time series (a DataFrame with ``t_s``, ``mode``,
        ``pa_Pa``, ``pb_Pa``), for the first-mode and PTest4 pressure facts.
    """
    ts = timeseries or {}
    facts: list[Fact] = []
    have = [n for n in PUBLISHED if n in metrics]
    stalled = [n for n in have if metrics[n].get("stalled")]
    facts.append(Fact(
        "moves", "every published test makes every move (none stalled)",
        "all 14 made every move", f"{len(have) - len(stalled)}/{len(have)} made every move"
        + (f"; stalled: {', '.join(stalled)}" if stalled else ""),
        (not stalled) if len(have) == len(PUBLISHED) else (False if stalled else None)))
    short = [n for n in SHORT_TESTS if n in metrics]
    unsettled = sum(1 for n in short for fl in metrics[n].get("sse_flags", []) if fl == "#")
    facts.append(Fact(
        "unsettled", "at most 2 dwells never settle ('#') over the 12 short tests",
        "all settled", f"{unsettled} unsettled dwell(s)",
        (unsettled <= 2) if len(short) == len(SHORT_TESTS) else None))
    for name, ref in RIG.items():
        m = metrics.get(name)
        for k, rv in ref.items():
            if k == "energy_J":
                v = None if m is None else m["energy_J"]["system"]
                vc = name.startswith("V")
                tol = "within +-10 %" if vc else "within 1.5x"
                met = None if m is None else (abs(v / rv - 1) <= 0.10 if vc else _within(v, rv, 1.5))
            else:
                v = None if m is None else m.get(k)
                tol = "within 1.5x"
                met = None if m is None else _within(v, rv, 1.5)
            facts.append(Fact(f"{name}.{k}", f"{name} {k} {tol} of the rig's", _f(rv), _f(v), met))
    for name, (t_rig, mode_rig) in RIG_START.items():
        fm = _first_move(ts.get(name))
        met = None if name not in ts else (fm is not None and fm[1] == mode_rig
                                          and abs(fm[0] - t_rig) <= START_TOL_S + 1e-9)
        facts.append(Fact(f"{name}.start", f"{name} first leaves M1 at {t_rig:.2f} s "
                          f"(+-{START_TOL_S:.2f} s) with M{mode_rig}",
                          f"{t_rig:.2f} s, M{mode_rig}",
                          "never" if fm is None else f"{fm[0]:.2f} s, M{fm[1]}", met))
    d = ts.get("PTest4")
    if d is not None:
        t = np.asarray(d["t_s"])
        sel = (t >= 3.5) & (t <= 4.5)
        pmin = float(min(np.min(np.asarray(d["pa_Pa"])[sel]), np.min(np.asarray(d["pb_Pa"])[sel]))) / 1e3
        facts.append(Fact("PTest4.pressure", "PTest4 chamber pressures stay above 260 kPa during "
                          "3.5-4.5 s", "> 260 kPa", f"min {pmin:.0f} kPa", pmin > PTEST4_P_MIN_KPA))
    else:
        facts.append(Fact("PTest4.pressure", "PTest4 chamber pressures stay above 260 kPa during "
                          "3.5-4.5 s", "> 260 kPa", "—", None))
    e = {n: metrics[n]["energy_J"]["system"] for n in ("PTest3", "PTest4", "PTest5", "PTest6")
         if n in metrics}
    if len(e) == 4 and e["PTest3"] > 0 and e["PTest4"] > 0:
        r5, r6 = e["PTest5"] / e["PTest3"], e["PTest6"] / e["PTest4"]
        facts.append(Fact("energy_terms", "the energy terms cut DPC energy to roughly a third: "
                          "PTest5 <= 1/2 of PTest3 (and PTest6 of PTest4 reported)",
                          "about 1/3", f"PTest5/PTest3 {r5:.2f}, PTest6/PTest4 {r6:.2f}", r5 <= 0.5))
    else:
        facts.append(Fact("energy_terms", "PTest5 <= 1/2 of PTest3's energy", "about 1/3", "—", None))
    p2, p4 = metrics.get("PTest2"), metrics.get("PTest4")
    if p2 and p4 and p2.get("msse_mm") is not None and p4.get("msse_mm") is not None:
        better = p4["msse_mm"] < 0.8 * p2["msse_mm"] and p4["mos_mm"] < 0.8 * p2["mos_mm"]
        facts.append(Fact("horizon", "a longer horizon does not improve steady state or overshoot: "
                          "PTest4 not better than PTest2 by 20 % in both MSSE and MOS",
                          "no improvement",
                          f"MSSE {p2['msse_mm']:.2f} -> {p4['msse_mm']:.2f}, "
                          f"MOS {p2['mos_mm']:.2f} -> {p4['mos_mm']:.2f} mm", not better))
    else:
        facts.append(Fact("horizon", "PTest4 not better than PTest2", "no improvement", "—", None))
    dl, vl = metrics.get("DPC-long"), metrics.get("VC-long")
    if dl and vl and not dl.get("stalled") and not vl.get("stalled"):
        def g(m: Mapping[str, Any], k: str) -> float:
            v = m.get(k)
            return math.nan if v is None else float(v)

        rows = [("rmse_mm", "<"), ("mae_mm", "<"), ("msse_mm", ">"), ("mos_mm", ">")]
        ok = all((g(dl, k) < g(vl, k)) if op == "<" else (g(dl, k) > g(vl, k)) for k, op in rows)
        sd = g(dl, "sdsse_mm") / g(vl, "sdsse_mm") if g(vl, "sdsse_mm") > 0 else math.nan
        facts.append(Fact("long", "long tests: DPC lower RMSE and MAE than VC, VC lower MSSE and "
                          "MOS, SDSSE about the same (ratio within 0.5-2)",
                          "DPC better in transients, VC at steady state",
                          ", ".join(f"{k} {g(dl, k):.2f}/{g(vl, k):.2f}" for k, _ in rows)
                          + f", SDSSE ratio {sd:.2f}", ok and 0.5 <= sd <= 2.0))
    else:
        facts.append(Fact("long", "long tests: DPC better transients, VC better steady state",
                          "as stated", "stalled or missing" if (dl or vl) else "—",
                          False if (dl or vl) else None))
    return facts


# --------------------------------------------------------------------------- SPEC 16.3
#: SPEC 16.3: the scored columns of a short test, with the band [lo, hi] as a ratio to the
#: rig's value (``None`` for the start time, scored as an absolute difference) and the
#: smallest rig value for which the cell is scored
CELL_RULES: tuple[tuple[str, str, float, float, float], ...] = (
    # (cell, metric key, lo, hi, minimum rig value)
    ("rmse", "rmse_mm", 0.67, 1.5, 0.0),
    ("mae", "mae_mm", 0.5, 2.0, 0.0),
    ("mos", "mos_mm", 0.5, 2.0, 0.5),
    ("msse", "msse_mm", 1.0 / 3.0, 3.0, 0.1),
    ("energy", "system_J", 0.67, 1.5, 0.0),       # DPC; VC: +-5 % (VC_ENERGY_BAND)
    ("start", "start_s", math.nan, math.nan, 0.0),  # +-START_CELL_TOL_S
)
VC_ENERGY_BAND = (0.95, 1.05)
START_CELL_TOL_S = 0.04
#: published column -> the twin's metrics.json value
_TWIN_VALUE = {
    "rmse_mm": lambda m: m.get("rmse_mm"), "mae_mm": lambda m: m.get("mae_mm"),
    "mos_mm": lambda m: m.get("mos_mm"), "msse_mm": lambda m: m.get("msse_mm"),
    "system_J": lambda m: (m.get("energy_J") or {}).get("system"),
    "pump_J": lambda m: (m.get("energy_J") or {}).get("pump"),
    "valve_J": lambda m: (m.get("energy_J") or {}).get("valve"),
    "start_s": lambda m: m.get("start_time_s"), "settling_s": lambda m: m.get("settling_time_s"),
}


@dataclass(frozen=True)
class Cell:
    """One scored cell of SPEC 16.3: a short test's metric against the rig's.

    Attributes
    ----------
    test, cell : str
        Test name and cell name (``rmse``, ``mae``, ``mos``, ``msse``, ``energy``, ``start``).
    twin, rig : float or None
        The twin's value and the rig's (mm, J or s as the metric).
    lo, hi : float
        The band: ``lo <= twin <= hi`` is in band.
    in_band : bool
        Whether the twin's value lies in the band (False for a missing value).
    distance : float
        How far outside the band, in band widths of log ratio (ratio cells) or of
        the tolerance (start time); 0 in band, capped at 1 for a missing value.
    """

    test: str
    cell: str
    twin: float | None
    rig: float
    lo: float
    hi: float
    in_band: bool
    distance: float


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def twin_value(m: Mapping[str, Any], column: str) -> float | None:
    """The twin's value of a published column (``rmse_mm``, ``system_J``, ``start_s``, ...,
    ``sse3_mm``, ``os2_mm``) from a metrics.json dict; None where it has none."""
    if column in _TWIN_VALUE:
        return _num(_TWIN_VALUE[column](m))
    for prefix, key in (("sse", "sse_mm"), ("os", "os_mm")):
        if column.startswith(prefix) and column.endswith("_mm") and column[len(prefix):-3].isdigit():
            j = int(column[len(prefix):-3]) - 1
            vals = m.get(key) or []
            return _num(vals[j]) if 0 <= j < len(vals) else None
    raise KeyError(f"no twin value for the published column {column!r}")


def score_cells(name: str, m: Mapping[str, Any], published: Mapping[str, Any]) -> list[Cell]:
    """The SPEC 16.3 cells of one short test: ``m`` is its metrics.json content and
    ``published`` its row of :func:`pneumpc.data.short_tests`. Cells whose rig value is
    below the scoring minimum (MOS < 0.5 mm, MSSE < 0.1 mm) are left out."""
    cells: list[Cell] = []
    vc = published["circuit"] == "VC"
    for cell, col, lo, hi, min_rig in CELL_RULES:
        rig = published.get(col)
        if rig is None or rig < min_rig:
            continue
        v = twin_value(m, col)
        if cell == "start":
            a, b = rig - START_CELL_TOL_S, rig + START_CELL_TOL_S
            inb = v is not None and a - 1e-9 <= v <= b + 1e-9
            dist = 1.0 if v is None else max(0.0, abs(v - rig) - START_CELL_TOL_S) / START_CELL_TOL_S
        else:
            if cell == "energy" and vc:
                lo, hi = VC_ENERGY_BAND
            a, b = lo * rig, hi * rig
            inb = v is not None and a <= v <= b
            if v is None or v <= 0 or rig <= 0:
                dist = 0.0 if inb else 1.0
            else:
                width = math.log(hi / lo) / 2.0
                dist = max(0.0, math.log(a / v), math.log(v / b)) / width
        cells.append(Cell(name, cell, v, float(rig), a, b, bool(inb), min(float(dist), 10.0)))
    return cells


#: the published columns the "Published and reproduced" table shows, in its order, with the
#: cell of SPEC 16.3 each is scored by (None: shown, not scored)
PUBLISHED_COLUMNS: tuple[tuple[str, str | None], ...] = (
    ("rmse_mm", "rmse"), ("mae_mm", "mae"), ("msse_mm", "msse"), ("mos_mm", "mos"),
    ("start_s", "start"), ("settling_s", None), ("pump_J", None), ("valve_J", None),
    ("system_J", "energy"),
)


@dataclass(frozen=True)
class PublishedRow:
    """One published number beside the twin's (SPEC 16.4).

    Attributes
    ----------
    test, column : str
        Short test and published column (``rmse_mm``, ``system_J``, ``sse3_mm``, ...).
    rig : float or None
        The rig's published value (None where the source has none, e.g. a ``#`` dwell).
    median, low, high : float or None
        The twin's median and range over the seeds.
    ratio : float or None
        ``median / rig`` (None for the start time and where either is missing or 0).
    cell : Cell or None
        The SPEC 16.3 cell when the column is scored, from the twin's median.
    rig_flag, twin_flags : str
        Per-dwell columns: the rig's flag and the twin's flag on each seed (``"."`` for none).
    """

    test: str
    column: str
    rig: float | None
    median: float | None
    low: float | None
    high: float | None
    ratio: float | None
    cell: Cell | None = None
    rig_flag: str = ""
    twin_flags: str = ""


def published_rows(runs: Mapping[str, Sequence[Mapping[str, Any]]],
                   published: Sequence[Mapping[str, Any]]) -> list[PublishedRow]:
    """Every published number of the short tests beside the twin's median and range.

    Parameters
    ----------
    runs : mapping
        Test name -> the metrics.json dicts of its seeds (seed 0 first).
    published : sequence
        The rows of :func:`pneumpc.data.short_tests`.

    Returns
    -------
    list of PublishedRow
        Per test: the :data:`PUBLISHED_COLUMNS`, then ``sse1_mm`` .. ``sse5_mm`` and
        ``os1_mm`` .. ``os5_mm`` with the flags; tests without runs are left out.
    """
    out: list[PublishedRow] = []
    for row in published:
        name = row["test"]
        ms = list(runs.get(name) or [])
        if not ms:
            continue
        cells = {c.cell: c for c in score_cells(name, median_metrics(ms), row)}
        cols = [(c, cell) for c, cell in PUBLISHED_COLUMNS]
        cols += [(f"sse{j}_mm", None) for j in range(1, 6)] + [(f"os{j}_mm", None) for j in range(1, 6)]
        for col, cell in cols:
            vals = [twin_value(m, col) for m in ms]
            have = [v for v in vals if v is not None]
            med = _median_of(vals)
            rig = row.get(col)
            ratio = (med / rig if (med is not None and rig not in (None, 0) and col != "start_s")
                     else None)
            flag_col = col.replace("_mm", "_flag")
            twin_flags = ""
            if col.startswith("sse"):
                j = int(col[3:-3]) - 1
                twin_flags = " ".join((m.get("sse_flags") or [""] * 5)[j] or "." for m in ms)
            out.append(PublishedRow(name, col, rig, med, min(have) if have else None,
                                    max(have) if have else None, ratio,
                                    cells.get(cell) if cell else None,
                                    row.get(flag_col, "") or "", twin_flags))
    return out


def _median_of(vals: Sequence[float | None]) -> float | None:
    have = sorted(v for v in vals if v is not None)
    if len(have) * 2 <= len(vals):
        return None
    n = len(have)
    return have[n // 2] if n % 2 else 0.5 * (have[n // 2 - 1] + have[n // 2])


def median_metrics(ms: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """A metrics dict holding the per-key median over seeds (for the scored cells)."""
    med: dict[str, Any] = {k: _median_of([twin_value(m, c) for m in ms]) for k, c in (
        ("rmse_mm", "rmse_mm"), ("mae_mm", "mae_mm"), ("mos_mm", "mos_mm"),
        ("msse_mm", "msse_mm"), ("start_time_s", "start_s"))}
    med["energy_J"] = {"system": _median_of([twin_value(m, "system_J") for m in ms])}
    return med


def count_cells(rows: Sequence[PublishedRow]) -> tuple[int, int]:
    """(cells in band, cells scored) over the rows of :func:`published_rows`."""
    cells = [r.cell for r in rows if r.cell is not None]
    return sum(c.in_band for c in cells), len(cells)
