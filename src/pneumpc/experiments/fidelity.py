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

__all__ = ["RIG", "Fact", "score_facts", "SHORT_TESTS", "LONG_TESTS", "PUBLISHED", "ACCEPTANCE"]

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
