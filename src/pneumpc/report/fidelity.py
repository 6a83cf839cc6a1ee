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

from pneumpc.data import short_tests
from pneumpc.experiments.fidelity import PUBLISHED, count_cells, published_rows, score_cells, score_facts
from pneumpc.report.doc import Table, fmt
from pneumpc.report.tables import long_pairs

__all__ = ["LITERAL_SUFFIX", "literal_name", "add_fidelity_sections", "saving_line",
           "add_published_section", "add_readings_section", "seed_name", "reading_name",
           "EXTRA_SEEDS", "OTHER_READINGS"]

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
          f"({sum(bool(f.met) for f in acc)} of the {len(acc)} acceptance facts of 0.2). The default "
          "reading is the twin calibrated on the published short tests (`make calibrate`, "
          "docs/fidelity.md); the published weights and horizons are unchanged. A fact that is not met is a difference between the twin and the rig that "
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


# --------------------------------------------------------------------------- SPEC 16.4
#: the seeds the short tests run on for the published comparison (seed 0 is the plain run)
EXTRA_SEEDS: tuple[int, ...] = (1, 2)
#: the readings reproduce runs beside the default, in the report's order (SPEC 10.2, 16)
OTHER_READINGS: tuple[str, ...] = ("rig-0.2", "literal")


def seed_name(name: str, seed: int) -> str:
    """The reproduce run name of ``name`` on noise seed ``seed`` (0: the plain name)."""
    return name if seed == 0 else f"{name}@seed{seed}"


def reading_name(name: str, reading: str) -> str:
    """The reproduce run name of ``name`` under another reading (``NAME@rig-0.2``)."""
    return f"{name}@{reading}"


def _seed_runs(runs: Mapping[str, dict], name: str) -> list[dict]:
    out = []
    for s in (0, *EXTRA_SEEDS):
        r = runs.get(seed_name(name, s))
        if r is not None and r.get("metrics") is not None:
            out.append(r["metrics"])
    return out


def _v(x: Any, spec: str = ".2f") -> str:
    return fmt(x) if spec == ".2f" else ("—" if x is None else format(x, spec))


def add_published_section(doc: Any, runs: Mapping[str, dict], tables: list, variant: str) -> None:
    """"Published and reproduced" (SPEC 16.4): every published short-test number beside the
    twin's median and range over the seeds, the ratio and the SPEC 16.3 band; the per-dwell
    SSE and OS with both sides' flags; the cell count of each reading run."""
    published = short_tests()
    seeds = {r["test"]: _seed_runs(runs, r["test"]) for r in published}
    seeds = {k: v for k, v in seeds.items() if v}
    if not seeds:
        return
    rows = published_rows(seeds, published)
    inb, n = count_cells(rows)
    seed0 = [c for r in published if r["test"] in seeds
             for c in score_cells(r["test"], seeds[r["test"]][0], r)]
    n_seeds = max(len(v) for v in seeds.values())
    doc.h(2, "Published and reproduced (SPEC 11.1, 16)")
    lines = [f"**{inb} of {n} scored cells in band** (SPEC 16.3) for the {variant} reading at the "
             f"median of {n_seeds} noise seed(s); {sum(c.in_band for c in seed0)} of {len(seed0)} "
             "on seed 0 alone."]
    for reading in OTHER_READINGS:
        other = {r["test"]: [runs[reading_name(r["test"], reading)]["metrics"]] for r in published
                 if reading_name(r["test"], reading) in runs}
        if other:
            cells = [c for r in published if r["test"] in other
                     for c in score_cells(r["test"], other[r["test"]][0], r)]
            lines.append(f"The {reading} reading: {sum(c.in_band for c in cells)} of {len(cells)} "
                         "cells in band (seed 0).")
    doc.p(" ".join(lines) + " Calibration on these short tests; the long tests are the "
          "independent check (they are not in the calibration's objective: docs/fidelity.md). "
          "Bands: RMSE 0.67-1.5x of the rig's, MAE 0.5-2x, MOS 0.5-2x, MSSE 0.33-3x, system "
          "energy 0.67-1.5x (DPC) or +-5 % (VC), start time +-0.04 s. Flags as SPEC 7 "
          "(`*` settled late, `**` leakage drift, `+` both, `#` never settled); the twin's flags "
          "are decided by the rules of docs/experiments.md, the rig's are the source's.")
    units = {"_mm": "mm", "_J": "J", "_s": "s"}
    main_rows = []
    for r in rows:
        if r.column.startswith(("sse", "os")) and r.column not in ("msse_mm",):
            continue
        unit = next(u for k, u in units.items() if r.column.endswith(k))
        spec = ".1f" if unit == "J" else ".2f"
        c = r.cell
        main_rows.append([
            r.test, f"{r.column.rsplit('_', 1)[0]} [{unit}]", _v(r.rig, spec), _v(r.median, spec),
            "—" if r.low is None else f"{_v(r.low, spec)}-{_v(r.high, spec)}",
            "—" if r.ratio is None else f"{r.ratio:.2f}",
            "—" if c is None else f"{_v(c.lo, spec)}-{_v(c.hi, spec)}",
            "—" if c is None else ("yes" if c.in_band else "**no**")])
    t = Table("published_and_reproduced", "Every published short-test number beside the twin's",
              pd.DataFrame(main_rows, columns=["test", "quantity", "rig (published)", "twin median",
                                               "twin range", "ratio", "band", "in band"]),
              f"Twin: median and range over seeds 0-{n_seeds - 1}; ratio = twin median / rig.")
    tables.append(t)
    doc.table(t)
    dwell_rows = []
    for r in rows:
        if not r.column.startswith("sse") or r.column == "msse_mm":
            continue
        j = int(r.column[3:-3])
        os_r = next(x for x in rows if x.test == r.test and x.column == f"os{j}_mm")
        dwell_rows.append([r.test, j, _v(r.rig) + (f" {r.rig_flag}" if r.rig_flag else ""),
                           _v(r.median), r.twin_flags or "—",
                           _v(os_r.rig) + (f" {os_r.rig_flag}" if os_r.rig_flag else ""),
                           _v(os_r.median)])
    t = Table("published_dwells", "Per dwell: steady-state error and overshoot, rig and twin",
              pd.DataFrame(dwell_rows, columns=["test", "dwell", "rig SSE [mm] flag", "twin SSE [mm]",
                                                "twin flags (per seed)", "rig OS [mm] flag",
                                                "twin OS [mm]"]),
              "SSE = mean of yd - y over the window of SPEC 7; twin values are medians over the "
              "seeds ('—' where fewer than half the seeds settled).")
    tables.append(t)
    doc.table(t)


def add_readings_section(doc: Any, runs: Mapping[str, dict], variant: str) -> None:
    """The DPC-versus-VC saving after 1, 11, 13, 24, 26, 29 cycles for every reading run."""
    lines = []
    for reading, suffix in ((variant, ""), *((r, "@" + r) for r in OTHER_READINGS)):
        rr = {n: runs[n + suffix] for n in PUBLISHED if n + suffix in runs}
        for pr in long_pairs(rr):
            line = saving_line(pr) if pr["saving_rows"] else pr["headline"]
            stalled = [n for n in (pr["dpc"], pr["vc"]) if rr[n]["metrics"].get("stalled")]
            lines.append(f"{reading} reading: {line}" + (f" **{' and '.join(stalled)} stalled: not a valid comparison.**"
                            if stalled else ""))
    if lines:
        doc.h(2, "The readings side by side: DPC-versus-VC energy saving (SPEC 6.3, 16)")
        doc.ul(lines)
