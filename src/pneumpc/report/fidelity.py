"""Report sections on the readings of the source (issue 9, SPEC 5.3 [revised], 11).

* **Fidelity to the rig** -- every SPEC 11 fact, met or not, for the default
  reading and (when its runs are there) the literal one, side by side;
* **Literal reading** -- the published tests under the printed reading:
  which made every move, which stalled and why, and what its long-test
  energy comparison would say.

``reproduce`` runs the literal reading of the published tests beside the
default one, in folders ``DIR/NAME@literal/`` (:data:`LITERAL_SUFFIX`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import pandas as pd

from pneumpc.experiments.fidelity import PUBLISHED, score_facts
from pneumpc.report.doc import Table, fmt
from pneumpc.report.tables import long_pairs

__all__ = ["LITERAL_SUFFIX", "literal_name", "add_fidelity_sections", "saving_line"]

#: run-folder suffix of the literal reading's runs in a reproduce folder
LITERAL_SUFFIX = "@literal"

STALL_MECHANISM = (
    "Why the literal reading stalls (SPEC 5.3 [revised], docs/fidelity.md): the printed pump "
    "model, fed with the pump command only after the 2-sample actuation delay and with its own "
    "2-sample ARX delay and ~0.3 s spin-up, predicts almost no pump flow within a 6-step horizon. "
    "When a dwell has exhausted both chambers, no candidate predicts motion, every candidate costs "
    "the same, the tie rule picks M1, and the carriage stays where it is. The rig did not do this: "
    "every published test made every move there (SPEC 11).")


def literal_name(name: str) -> str:
    """The reproduce run name of ``name``'s literal-reading run."""
    return f"{name}{LITERAL_SUFFIX}"


def _series(out: Path, folder: str) -> Any:
    p = out / folder / "timeseries.parquet"
    if not p.exists():
        return None
    try:
        return pd.read_parquet(p, columns=["t_s", "mode", "pa_Pa", "pb_Pa"])
    except Exception:  # noqa: BLE001 - a fact that needs it is then "not checked"
        return None


def _facts(out: Path, runs: Mapping[str, dict], suffix: str) -> list[Any]:
    metrics = {n: runs[n + suffix]["metrics"] for n in PUBLISHED if n + suffix in runs}
    series = {n: _series(out, n + suffix) for n in metrics}
    return score_facts(metrics, {k: v for k, v in series.items() if v is not None})


def saving_line(pair: Mapping[str, Any]) -> str:
    """``"saving after N cycles: 1: a %, 11: b %, ..."`` of a long-test pair (report.tables.long_pairs)."""
    rows = pair.get("saving_rows") or []
    cells = ", ".join(f"{int(r[0])}: {r[3]:.1f} %" for r in rows)
    return f"DPC-versus-VC saving 1 - E_DPC/E_VC after N working cycles ({pair['dpc']} vs {pair['vc']}): {cells}."


def add_fidelity_sections(doc: Any, out: Path, runs: Mapping[str, dict], tables: list,
                          variant: str) -> None:
    """Append the two sections to ``doc`` (a report ``Doc``) and their tables to ``tables``.

    ``runs`` maps run names (plain for the report's own reading, ``NAME@literal``
    for the literal one) to loaded runs (:func:`pneumpc.report.tables.load_run`).
    """

    have_lit = any(literal_name(n) in runs for n in PUBLISHED)
    main = _facts(out, runs, "")
    rows = []
    lit = _facts(out, runs, LITERAL_SUFFIX) if have_lit else None

    def mark(m: Any) -> str:
        return "—" if m is None else ("met" if m else "**not met**")

    for i, f in enumerate(main):
        row = [f.text, f.rig, f.twin, mark(f.met)]
        if lit is not None:
            row += [lit[i].twin, mark(lit[i].met)]
        rows.append(row)
    cols = ["fact (SPEC 11)", "rig", f"twin, {variant} reading", "met"]
    if lit is not None:
        cols += ["twin, literal reading", "met (literal)"]
    doc.h(2, "Fidelity to the rig (SPEC 11)")
    n_met = sum(bool(f.met) for f in main if f.met is not None)
    n_chk = sum(1 for f in main if f.met is not None)
    acc = [f for f in main if f.acceptance and f.met is not None]
    doc.p(f"The {variant} reading meets {n_met} of the {n_chk} facts checked here "
          f"({sum(bool(f.met) for f in acc)} of the {len(acc)} acceptance facts). Chosen by the "
          "fidelity study (`make fidelity`, docs/fidelity.md); the published weights and horizons "
          "are unchanged. A fact that is not met is a difference between the twin and the rig that "
          "remains, reported as it is.")
    t = Table("fidelity_facts", "The rig's facts and the twin", pd.DataFrame(rows, columns=cols))
    tables.append(t)
    doc.table(t)
    if not have_lit:
        return
    doc.h(2, "Literal reading (the source's printed models, SPEC 10.2 `--variant literal`)")
    lrows = []
    stalled = []
    for n in PUBLISHED:
        r = runs.get(literal_name(n))
        if r is None:
            continue
        m = r["metrics"]
        d = runs.get(n, {}).get("metrics") if n in runs else None
        if m.get("stalled"):
            stalled.append(n)
        lrows.append([n, "**stalled**" if m.get("stalled") else "yes", fmt(m["rmse_mm"]),
                      fmt(m["msse_mm"]), fmt(m["energy_J"]["system"]),
                      "".join(fl or "." for fl in m["sse_flags"])[:30],
                      "—" if d is None else ("**stalled**" if d.get("stalled") else "yes"),
                      "—" if d is None else fmt(d["rmse_mm"])])
    doc.p(f"Under the literal reading {len(stalled)} of the {len(lrows)} published tests run here "
          f"stall{': ' + ', '.join(stalled) if stalled else ''}. " + STALL_MECHANISM)
    t = Table("literal_reading", "The published tests under the literal reading",
              pd.DataFrame(lrows, columns=["test", "every move made", "RMSE [mm]", "MSSE [mm]",
                                           "system energy [J]", "SSE flags",
                                           f"{variant} reading: every move",
                                           f"{variant} reading: RMSE [mm]"]))
    tables.append(t)
    doc.table(t)
    lit_runs = {n: runs[literal_name(n)] for n in PUBLISHED if literal_name(n) in runs}
    for pr in long_pairs(lit_runs):
        doc.p("Literal reading, " + pr["headline"])
