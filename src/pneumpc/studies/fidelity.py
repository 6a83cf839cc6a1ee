"""Score a study of the published tests against the rig's facts (SPEC 11, issue 9).

A fidelity study runs the 14 published tests (``experiments = [...]``) under
each configuration of its keys (``studies/fidelity.toml``). For each
configuration this groups the 14 runs, scores them with
:func:`pneumpc.experiments.fidelity.score_facts`, and writes

* ``fidelity.csv`` -- one row per configuration: its keys, facts met / checked,
  one column per fact (met or not), and per test: stalled, RMSE, MSSE,
  energy;
* ``fidelity.md`` -- the same as readable tables, best configuration first.

Ranking: most of the issue's acceptance facts met
(:data:`pneumpc.experiments.fidelity.ACCEPTANCE`), then most facts met, then
fewest stalled tests, then the smallest sum of RMSE over the short tests.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pandas as pd

from pneumpc.errors import PneumpcInputError
from pneumpc.experiments.fidelity import PUBLISHED, SHORT_TESTS, score_facts

__all__ = ["score_study"]


def _load(out: Path, run_dir: str) -> tuple[dict[str, Any] | None, Any]:
    d = out / run_dir
    try:
        m = json.loads((d / "metrics.json").read_text())
    except (OSError, ValueError):
        return None, None
    ts = None
    if (d / "timeseries.parquet").exists():
        ts = pd.read_parquet(d / "timeseries.parquet", columns=["t_s", "mode", "pa_Pa", "pb_Pa"])
    return m, ts


def score_study(study_dir: str | Path) -> pd.DataFrame:
    """Score every configuration of the study in ``study_dir``; write fidelity.csv/.md.

    Raises
    ------
    PneumpcInputError
        The folder holds no finished study, or the study has no ``experiment`` key.
    """
    out = Path(study_dir)
    try:
        df = pd.read_parquet(out / "results.parquet")
        keys = json.loads((out / "study.json").read_text())["identity"]["keys"]
    except (OSError, ValueError, KeyError):
        raise PneumpcInputError(f"{str(out)!r} holds no finished study (results.parquet, "
                                "study.json); run `pneumpc study run studies/fidelity.toml` first") from None
    if "experiment" not in keys:
        raise PneumpcInputError("a fidelity score needs a study over several experiments "
                                "(experiments = [...] in the study file)")
    cfg_keys = [k for k in keys if k != "experiment"]
    rows = []
    groups = df.groupby(cfg_keys, dropna=False, sort=False) if cfg_keys else [((), df)]
    for values, g in groups:
        values = values if isinstance(values, tuple) else (values,)
        metrics, series = {}, {}
        for _, r in g.iterrows():
            m, ts = _load(out, r["run_dir"])
            if m is not None and m.get("status") == "complete":
                metrics[r["experiment"]] = m
                if ts is not None:
                    series[r["experiment"]] = ts
        facts = score_facts(metrics, series)
        row: dict[str, Any] = dict(zip(cfg_keys, values))
        checked = [f for f in facts if f.met is not None]
        row["acceptance_met"] = sum(bool(f.met) for f in checked if f.acceptance)
        row["acceptance_checked"] = sum(1 for f in checked if f.acceptance)
        row["facts_met"] = sum(bool(f.met) for f in checked)
        row["facts_checked"] = len(checked)
        row["stalled_tests"] = sum(bool(m.get("stalled")) for m in metrics.values())
        row["missing_tests"] = len([n for n in PUBLISHED if n in set(g["experiment"])
                                    and n not in metrics])
        row["short_rmse_sum_mm"] = sum(metrics[n]["rmse_mm"] for n in SHORT_TESTS if n in metrics)
        for f in facts:
            row[f"fact:{f.key}"] = f.met
            row[f"twin:{f.key}"] = f.twin
        for n in PUBLISHED:
            m = metrics.get(n)
            row[f"{n}:stalled"] = None if m is None else bool(m.get("stalled"))
            row[f"{n}:rmse_mm"] = None if m is None else m.get("rmse_mm")
            row[f"{n}:msse_mm"] = None if m is None else m.get("msse_mm")
            row[f"{n}:energy_J"] = None if m is None else m["energy_J"]["system"]
            row[f"{n}:flags"] = None if m is None else "".join(fl or "." for fl in m["sse_flags"])
        rows.append(row)
    table = pd.DataFrame(rows).sort_values(
        ["acceptance_met", "facts_met", "stalled_tests", "short_rmse_sum_mm"],
        ascending=[False, False, True, True])
    table.to_csv(out / "fidelity.csv", index=False)
    (out / "fidelity.md").write_text(_markdown(table, cfg_keys))
    return table


def _cell(v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def _markdown(table: pd.DataFrame, keys: list[str]) -> str:
    lines = ["# Fidelity study: configurations scored against the rig's facts (SPEC 11)", ""]
    head = keys + ["acceptance met", "facts met", "stalled tests", "sum RMSE short [mm]"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for _, r in table.iterrows():
        vals = [r[k] for k in keys] + [f"{r['acceptance_met']}/{r['acceptance_checked']}",
                                       f"{r['facts_met']}/{r['facts_checked']}",
                                       r["stalled_tests"], r["short_rmse_sum_mm"]]
        lines.append("| " + " | ".join(_cell(v) for v in vals) + " |")
    for _, r in table.head(3).iterrows():
        lines += ["", "## " + ", ".join(f"{k} = {_cell(r[k])}" for k in keys), "",
                  "| test | stalled | RMSE [mm] | MSSE [mm] | energy [J] | SSE flags |",
                  "|---|---|---|---|---|---|"]
        for n in PUBLISHED:
            st = r[f"{n}:stalled"]
            st = "—" if st is None else ("**STALLED**" if st else "no")
            lines.append(f"| {n} | {st} | {_cell(r[f'{n}:rmse_mm'])} | "
                         f"{_cell(r[f'{n}:msse_mm'])} | {_cell(r[f'{n}:energy_J'])} | "
                         f"{_cell(r[f'{n}:flags'])} |")
        lines += ["", "| fact | met | twin |", "|---|---|---|"]
        for c in [c for c in table.columns if c.startswith("fact:")]:
            k = c[5:]
            lines.append(f"| {k} | {_cell(r[c])} | {_cell(r['twin:' + k])} |")
    return "\n".join(lines) + "\n"
