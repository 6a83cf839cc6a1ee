"""The report's tables over run folders: loading runs, the per-circuit tables, stalls, the
long-duration DPC/VC pairs and the parameter table (SPEC 6, 7).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import pandas as pd

from pneumpc.errors import PneumpcConfigError, PneumpcInputError
from pneumpc.experiments.metrics import MetricRules, compute_metrics, energy_saving
from pneumpc.experiments.profile import load_profile
from pneumpc.experiments.registry import LONG_PAIRS
from pneumpc.params import field_info, params_from_dict
from pneumpc.plant.options import PlantOptions
from pneumpc.report.doc import Table, fmt
from pneumpc.runs.records import read_status

__all__ = ["SAVING_CYCLES", "COMPARE_CYCLES", "load_run", "sse_cell", "sse_table", "os_table", "position_table",
           "energy_table", "stall_lines", "truncated_metrics", "long_pairs", "params_table"]

#: working cycles at which the saving is tabulated (SPEC 6.3)
SAVING_CYCLES: tuple[int, ...] = (1, 11, 13, 24, 26, 29)
#: working cycles of the long-duration DPC/VC comparison table
COMPARE_CYCLES = 29




def load_run(out_dir: Path, name: str) -> dict[str, Any] | None:
    """``{"metrics", "status", "dir", "figure"}`` of ``out_dir/name``, or None if absent."""
    d = Path(out_dir) / name
    st = read_status(d)
    mfile = d / "metrics.json"
    if st is None and not mfile.exists():
        return None
    metrics = json.loads(mfile.read_text()) if mfile.exists() else None
    fig = d / f"{name}.png"
    return {"metrics": metrics, "status": (st or {}).get("status", "unknown"),
            "reason": (st or {}).get("reason", ""), "dir": d, "figure": fig if fig.exists() else None}





def sse_cell(v: float | None, flag: str) -> str:
    return "#" if v is None else f"{v:.3f}{flag}"


def sse_table(runs: dict[str, dict], names: Sequence[str], circuit: str) -> Table:
    rows = []
    nmax = max((len(runs[n]["metrics"]["sse_mm"]) for n in names), default=0)
    for n in names:
        m = runs[n]["metrics"]
        cells = [sse_cell(v, f) for v, f in zip(m["sse_mm"], m["sse_flags"])]
        rows.append([n] + cells + [""] * (nmax - len(cells)) + [m["msse_mm"]])
    cols = ["test"] + [f"SSE{j + 1} [mm]" for j in range(nmax)] + ["MSSE [mm]"]
    return Table(f"sse_{circuit}", f"{circuit}: steady-state errors SSE_j (yd - y) and MSSE",
                 pd.DataFrame(rows, columns=cols),
                 "Flags: `*` settled late (window narrowed to its last 0.1 s), `**` leakage drift "
                 "with all valves closed, `+` both, `#` never reached steady state (no value; "
                 "stalled or never settled). Rules: docs/experiments.md.")


def os_table(runs: dict[str, dict], names: Sequence[str], circuit: str) -> Table:
    rows = []
    nmax = max((len(runs[n]["metrics"]["os_mm"]) for n in names), default=0)
    for n in names:
        m = runs[n]["metrics"]
        rows.append([n] + list(m["os_mm"]) + [None] * (nmax - len(m["os_mm"])) + [m["mos_mm"]])
    cols = ["test"] + [f"OS{j + 1}{' step' if j == 0 else ''} [mm]" for j in range(nmax)] + ["MOS [mm]"]
    return Table(f"os_{circuit}", f"{circuit}: overshoot per move (step, then each cycloid) and MOS",
                 pd.DataFrame(rows, columns=cols))


def position_table(runs: dict[str, dict], names: Sequence[str], circuit: str) -> Table:
    rows = []
    for n in names:
        m = runs[n]["metrics"]
        rows.append([n, m["rmse_mm"], m["mae_mm"], m["msse_mm"], m["mos_mm"], m["start_time_s"],
                     m["settling_time_s"], m["mode_switches"], m.get("switches_per_s")])
    cols = ["test", "RMSE [mm]", "MAE [mm]", "MSSE [mm]", "MOS [mm]", "start time [s]",
            "settling time [s]", "mode switches", "switches/s"]
    return Table(f"position_{circuit}", f"{circuit}: position metrics", pd.DataFrame(rows, columns=cols),
                 "Start time: first sample the mode leaves M1; settling time: from the start time "
                 "until the position stays within one encoder count for 10 samples (or, with all valves "
                 "closed, creeps slower than 0.5 mm/s); see docs/experiments.md.")


def energy_table(runs: dict[str, dict], names: Sequence[str], circuit: str) -> Table:
    rows = []
    for n in names:
        m = runs[n]["metrics"]
        e = m["energy_J"]
        row = [n, e["pump"], e["valve"], e["system"]]
        if circuit == "VC":
            row += [m.get("init_energy_J"), m.get("init_time_s"), m.get("tank_pressure_drop_kPa"),
                    len(m.get("replenishments") or [])]
        rows.append(row)
    cols = ["test", "pump [J]", "valve [J]", "system [J]"]
    note = ""
    if circuit == "VC":
        cols += ["pre-charge energy [J]", "pre-charge time [s]", "tank pressure drop [kPa]",
                 "replenishments"]
        note = ("Short VC tests include the tank pre-charge in the pump and system totals (SPEC 7); "
                "the long test reports it separately.")
    return Table(f"energy_{circuit}", f"{circuit}: electrical energy", pd.DataFrame(rows, columns=cols), note)


def _ranges(nums: Sequence[int]) -> str:
    """``[1, 2, 3, 5]`` -> ``"1-3, 5"``."""
    out: list[str] = []
    for n in nums:
        if out and isinstance(out[-1], list) and out[-1][1] == n - 1:
            out[-1][1] = n
        else:
            out.append([n, n])  # type: ignore[arg-type]
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in out)  # type: ignore[misc]


def stall_lines(runs: dict[str, dict], names: Sequence[str]) -> list[str]:
    lines = []
    for n in names:
        m = runs[n]["metrics"]
        bad = [(j + 1, note) for j, (f, note) in enumerate(zip(m["sse_flags"], m["sse_notes"])) if f == "#"]
        if not bad:
            continue
        stalls = _ranges([j for j, note in bad if note.startswith("stalled")])
        other = _ranges([j for j, note in bad if not note.startswith("stalled")])
        parts = []
        if stalls:
            parts.append(f"**stalled**: the carriage did not make the move (never came within 10 % of the move "
                         f"distance of the setpoint, or sat there already after a previous stall) "
                         f"in dwell(s) {stalls}" + (f" (all {len(m['sse_flags'])})" if len(bad) == len(m["sse_flags"]) and not other else ""))
        if other:
            parts.append(f"never settled in dwell(s) {other}")
        lines.append(f"**{n}**: " + "; ".join(parts) + " (SSE `#`).")
    return lines


def truncated_metrics(run: dict, cycles: int) -> dict[str, Any] | None:
    """Metrics of a long run over its first ``cycles`` working cycles.

    A run of a trajectory file (``metrics.json`` ``trajectory``, SPEC 17.1) is scored on that
    file's dwells and cycles, read again and checked against the recorded hash; None when the
    time series, or that file as it was, is no longer there.
    """
    m = run["metrics"]
    ts = run["dir"] / "timeseries.parquet"
    if not ts.exists():
        return None
    profile = None
    if m.get("trajectory"):
        try:
            profile = load_profile(m["trajectory"]["file"], m["trajectory"].get("sha256") or None)
        except (PneumpcConfigError, PneumpcInputError, OSError, KeyError):
            return None
    df = pd.read_parquet(ts)
    rules = MetricRules(**m.get("metric_rules", {}))
    return compute_metrics(
        df, experiment=m["experiment"], circuit=m["circuit"], n_patterns=int(m["n_patterns"]),
        init_time_s=float(m.get("init_time_s") or 0.0), init_energy_J=float(m.get("init_energy_J") or 0.0),
        init_in_totals=bool(m.get("init_in_totals")), upto_cycles=cycles, rules=rules,
        idle_s=float((m.get("config") or {}).get("idle_s", 0.0) or 0.0), profile=profile,
    )



def long_pairs(runs: dict[str, dict]) -> list[dict[str, Any]]:
    """Saving and comparison of each DPC/VC long-duration pair present in ``runs``."""

    out = []
    for label, nd, nv in LONG_PAIRS:
        if nd not in runs or nv not in runs:
            continue
        d, v = runs[nd], runs[nv]
        e_d, e_v = d["metrics"]["energy_by_cycle_J"], v["metrics"]["energy_by_cycle_J"]
        sav = energy_saving(e_d, e_v)
        common = min(len(e_d), len(e_v))
        ns = [n for n in SAVING_CYCLES if n <= common]
        if common and common not in ns:
            ns.append(common)
        rows = [[n, e_d[n - 1], e_v[n - 1], 100.0 * sav[n - 1]] for n in ns]
        stalled = [n for n, r in ((nd, d), (nv, v)) if r["metrics"].get("stalled")]
        note = ""
        if stalled:
            note = (f"**{' and '.join(stalled)} stalled** (the carriage did not follow the setpoint in "
                    "some dwells, SSE `#`), so its energy is not that of a tracking controller and the "
                    "saving below must not be read as a result.")
        if ns:
            n = ns[-1]
            head = (f"{label}: after {n} working cycle(s) DPC ({nd}) used {e_d[n - 1]:.0f} J and VC ({nv}) "
                    f"{e_v[n - 1]:.0f} J including its {v['metrics'].get('init_energy_J') or 0:.0f} J "
                    f"tank pre-charge: saving 1 - E_DPC/E_VC = **{100 * sav[n - 1]:.1f} %**"
                    + (" (DPC used more)" if sav[n - 1] < 0 else ""))
            head += f" — but {' and '.join(stalled)} stalled, so this is not a valid comparison." if stalled else "."
        else:
            head = f"{label}: no completed working cycle to compare."
        cyc = min(COMPARE_CYCLES, int(d["metrics"]["n_patterns"]), int(v["metrics"]["n_patterns"]))
        md = truncated_metrics(d, cyc) or d["metrics"]
        mv = truncated_metrics(v, cyc) or v["metrics"]
        comp = []
        for key, lab in (("rmse_mm", "RMSE [mm]"), ("mae_mm", "MAE [mm]"), ("msse_mm", "MSSE [mm]"),
                         ("mos_mm", "MOS [mm]"), ("sdsse_mm", "SDSSE [mm]")):
            comp.append([lab, fmt(md.get(key)), fmt(mv.get(key))])
        comp.append(["initial energy [J]", fmt(0.0), fmt(mv.get("init_energy_J"))])
        comp.append(["initialisation time [s]", fmt(0.0), fmt(mv.get("init_time_s"))])
        comp.append([f"system energy after {cyc} cycles [J]", fmt((md["energy_by_cycle_J"] or [None])[-1]),
                     fmt((mv["energy_by_cycle_J"] or [None])[-1])])
        comp.append(["mode switches", str(md["mode_switches"]), str(mv["mode_switches"])])
        comp.append(["SSE flagged # (of dwells)", f"{md['sse_flags'].count('#')} of {len(md['sse_flags'])}",
                     f"{mv['sse_flags'].count('#')} of {len(mv['sse_flags'])}"])
        out.append({"label": label, "dpc": nd, "vc": nv, "saving_rows": rows, "headline": head,
                    "note": note, "cycles": cyc,
                    "compare": pd.DataFrame(comp, columns=["metric", "DPC", "VC"], dtype=object)})
    return out



def params_table(runs: dict[str, dict], names: Sequence[str]) -> Table | None:
    """Every model parameter and plant option of the first run, with unit and source."""

    cfg = next((runs[n]["metrics"].get("config") for n in names if n in runs), None)
    if not cfg:
        return None
    rows = []
    params = params_from_dict(cfg["params"])
    for r in field_info(params):
        rows.append([f"params.{r['key']}", _val(r["value"]), r["unit"], r["source"], r["doc"]])
    plant = PlantOptions().replace(**cfg["plant"])
    for r in field_info(plant):
        rows.append([f"plant.{r['key']}", _val(r["value"]), r["unit"], r["source"], r["doc"]])
    return Table("parameters", "Parameters (first experiment; others differ only by the changes listed)",
                 pd.DataFrame(rows, columns=["key", "value", "unit", "source", "meaning"]),
                 "Source: `given` published, `assumed` our defensible choice, `calibrated` chosen so a "
                 "published fact holds (docs/assumptions.md).")


def _val(v: Any) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(f"{x:.4g}" if isinstance(x, float) else str(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)
