"""The reproduction report: Markdown, self-contained HTML, CSV tables, PNG figures (SPEC 6, 7).

:func:`build_report` reads the run folders ``DIR/NAME/`` (``metrics.json``,
``timeseries.parquet``, ``NAME.png``) that :func:`pneumpc.runs.runner.run_experiment`
wrote and produces

* ``DIR/report.md`` -- tables and links to the PNG figures;
* ``DIR/report.html`` -- the same content with every image embedded
  (base64), readable offline and mailable as one file;
* ``DIR/tables/*.csv`` -- every table;
* ``DIR/figures/*.png`` -- the report's own figures (cumulative energy).

Both documents are rendered from one list of blocks, so they always say the
same thing.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any, Sequence

import pandas as pd

from pneumpc._version import __version__
from pneumpc.params import DEFAULT_PARAMS
from pneumpc.report.comparison import add_comparison_section
from pneumpc.report.doc import Doc, Table, fmt, to_html, to_markdown
from pneumpc.report.fidelity import (
    add_fidelity_sections, add_published_section, add_readings_section, saving_line,
)
from pneumpc.report.tables import (
    SAVING_CYCLES,
    energy_table,
    load_run,
    long_pairs,
    os_table,
    params_table,
    position_table,
    sse_cell,
    sse_table,
    stall_lines,
)
from pneumpc.runs.figures import plot_cumulative_energy, save_figure

__all__ = ["build_report", "SAVING_CYCLES", "load_run", "beyond_period", "BEYOND_NOTE"]

#: the note under a solve-time table that flags a solve beyond the sample period (D-P10)
BEYOND_NOTE = (
    "**beyond Ts**: the solve-time statistics (p99, max) that exceed the run's sample period Ts "
    "(`params.timing.Ts`). These are wall-clock times inside a simulation that ran beside other runs "
    "on a possibly loaded machine, so a long maximum is often pre-emption by the operating system, "
    "not the solver; the simulation waits for the controller, so its results are unaffected. On a rig "
    "(`pneumpc rig run`) a solve beyond Ts is an overrun: that sample gets the safe mode (all outputs "
    "off) and the loop records it (`loop` in metrics.json); `controller.time_budget_ms` bounds the "
    "branch and bound. Real-time figures: `pneumpc bench --json` on an idle machine.")


def _period_ms(m: dict[str, Any]) -> float:
    """The run's sample period Ts [ms] (``params.timing.Ts`` of its recorded config; SPEC 3: 10 ms)."""
    ts = m.get("config", {}).get("params", {}).get("timing", {}).get("Ts")
    return 1e3 * float(ts) if ts else 1e3 * DEFAULT_PARAMS.timing.Ts


def beyond_period(m: dict[str, Any]) -> str:
    """Which solve-time statistics of a run's metrics exceed its sample period: ``"**p99, max**"``,
    ``"**max**"`` or ``"no"`` (SPEC 5.4: a solve must fit in one sample period)."""
    ts = _period_ms(m)
    s = m.get("solve_time_ms") or {}
    over = [k for k in ("p99", "max") if s.get(k) is not None and s[k] == s[k] and s[k] > ts]
    return f"**{', '.join(over)}**" if over else "no"


def build_report(out_dir: str | Path, names: Sequence[str], *, title: str = "pneumpc reproduction report",
                 info: dict[str, Any] | None = None, variant: str = "rig",
                 literal: Sequence[str] = (), extra: Sequence[str] = ()) -> dict[str, Path]:
    """Write ``report.md``, ``report.html``, ``tables/*.csv`` and ``figures/*.png`` in ``out_dir``.

    Parameters
    ----------
    out_dir : path
        The reproduce folder holding one run folder per experiment.
    names : sequence of str
        Experiments to report, in order (missing runs are listed as such).
    title : str
        Document title.
    info : dict, optional
        Extra facts for the header (wall time, jobs, quick...).
    variant : str
        The reading of the source the main tables come from (SPEC 10.2).
    literal : sequence of str
        Run names of the literal reading beside it (``NAME@literal``), for the
        "Literal reading" and "Fidelity to the rig" sections.
    extra : sequence of str
        Further run names read for the comparisons: the short tests on more seeds
        (``NAME@seed1``) and the other readings (``NAME@rig-0.2``), for the
        "Published and reproduced" and readings sections (SPEC 16.4).

    Returns
    -------
    dict
        Paths of ``md``, ``html``, ``tables`` and ``figures``.
    """

    out = Path(out_dir)
    tables_dir = out / "tables"
    figs_dir = out / "figures"
    tables_dir.mkdir(parents=True, exist_ok=True)
    figs_dir.mkdir(parents=True, exist_ok=True)
    info = dict(info or {})

    runs: dict[str, dict] = {}
    missing: list[str] = []
    for n in names:
        r = load_run(out, n)
        if r is None or r["metrics"] is None:
            missing.append(f"{n}: no result" + (f" (status {r['status']}: {r['reason']})" if r else ""))
            continue
        if r["status"] != "complete" or not r["metrics"].get("complete", False):
            missing.append(f"{n}: status {r['status']} ({r['reason'] or 'interrupted'}); "
                           "metrics below cover what was recorded")
        runs[n] = r
    for n in (*literal, *extra):
        r = load_run(out, n)
        if r is not None and r["metrics"] is not None:
            runs[n] = r
    tables: list[Table] = []
    doc = Doc()
    doc.h(1, title)
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    head = [f"pneumpc {__version__}, generated {now}"] + [f"{k}: {v}" for k, v in info.items()]
    doc.p("; ".join(head) + ".")
    doc.p("All runs are closed-loop simulations of the digital-twin plants (SPEC 4) driven by the "
          "DVMPC controllers (SPEC 5); positions in mm, energies in J, times in s. Metric rules "
          "and flag thresholds: `docs/experiments.md`.")
    doc.toc()

    # ---------------- headline
    headline: list[str] = []
    pairs = long_pairs(runs)

    for pr in pairs:
        headline.append(pr["headline"])
        if pr["saving_rows"]:
            headline.append(saving_line(pr))
    for n in ("PTest5", "VTest6"):
        if n in runs:
            m = runs[n]["metrics"]
            headline.append(f"{n}: RMSE {m['rmse_mm']:.2f} mm, MSSE {fmt(m['msse_mm'])} mm, "
                            f"system energy {m['energy_J']['system']:.1f} J"
                            + (" (**stalled**)" if m.get("stalled") else "") + ".")
    stall = stall_lines(runs, [n for n in names if n in runs])
    doc.h(2, "Summary")
    doc.ul(headline or ["(no long-duration pair in this report)"])
    if stall:
        doc.p("Tests that did not reach steady state somewhere (reported as they ran; nothing was "
              "re-tuned):")
        doc.ul(stall)
    if missing:
        doc.p("Runs missing or incomplete:")
        doc.ul(missing)
    doc.p(f"Reading of the source: **{variant}** (SPEC 10.2; `--variant literal` gives the printed "
          "reading, docs/fidelity.md).")
    add_published_section(doc, runs, tables, variant)
    add_fidelity_sections(doc, out, runs, tables, variant)
    add_readings_section(doc, runs, variant)

    # ---------------- per-circuit tables
    for circuit, label in (("DPC", "DPC with DVMPC3P"), ("VC", "VC with DVMPC3V")):
        short = [n for n in names if n in runs and runs[n]["metrics"]["circuit"] == circuit
                 and not runs[n]["metrics"].get("long")
                 and runs[n]["metrics"].get("config", {}).get("controller", {}).get("kind", "dvmpc") == "dvmpc"]
        if not short:
            continue
        doc.h(2, f"Parameter studies: {label}")
        for t in (sse_table(runs, short, circuit), os_table(runs, short, circuit),
                  position_table(runs, short, circuit), energy_table(runs, short, circuit)):
            tables.append(t)
            doc.table(t)

    # ---------------- long tests
    long_runs = [n for n in names if n in runs and runs[n]["metrics"].get("long")]
    if long_runs:
        doc.h(2, "Long-duration comparison (SPEC 6.3)")
        curves = {}
        for n in long_runs:
            m = runs[n]["metrics"]
            label = f"{m['circuit']}: {n}" + (" (incl. pre-charge)" if m["circuit"] == "VC" else "")
            if m.get("stalled"):
                label += " — stalled"
            curves[label] = m["energy_by_cycle_J"]
        fig_path = figs_dir / "cumulative_energy.png"
        save_figure(plot_cumulative_energy(curves, marks=SAVING_CYCLES), fig_path)
        doc.img(fig_path, "figures/cumulative_energy.png",
                "Cumulative system energy after each completed working cycle (VC includes its pre-charge)")
        curve_rows = []
        for label, e in curves.items():
            curve_rows += [[label, i + 1, v] for i, v in enumerate(e)]
        tables.append(Table("cumulative_energy", "Cumulative system energy per working cycle",
                            pd.DataFrame(curve_rows, columns=["test", "cycle N", "energy [J]"])))  # CSV only
        for k, pr in enumerate(pairs):
            suffix = "" if k == 0 else f"_{k + 1}"
            doc.h(3, f"DPC vs VC, {pr['label']}: {pr['dpc']} vs {pr['vc']}")
            if pr["note"]:
                doc.p(pr["note"])
            if pr["saving_rows"]:
                t = Table(f"energy_saving{suffix}", f"Energy saving of DPC over VC, 1 - E_DPC/E_VC "
                          f"({pr['dpc']} vs {pr['vc']})",
                          pd.DataFrame(pr["saving_rows"], columns=["cycles N", "E_DPC [J]", "E_VC [J]", "saving [%]"]))
                tables.append(t)
                doc.table(t)
            t = Table(f"comparison{suffix}", f"{pr['dpc']} vs {pr['vc']} over the first {pr['cycles']} working cycles",
                      pr["compare"], "DPC needs no initialisation; VC first charges its tank to 200 kPa.")
            tables.append(t)
            doc.table(t)
        for n in long_runs:
            m = runs[n]["metrics"]
            tables.append(Table(f"sse_{n}", f"{n}: SSE per dwell", pd.DataFrame({
                "dwell": range(1, len(m["sse_mm"]) + 1),
                "SSE [mm]": [sse_cell(v, f) for v, f in zip(m["sse_mm"], m["sse_flags"])],
                "OS [mm]": m["os_mm"][: len(m["sse_mm"])]})))  # CSV only
            if m["circuit"] == "VC":
                rep = pd.DataFrame(m.get("replenishments") or [], columns=["start_s", "duration_s", "energy_J"])
                rep.insert(0, "#", range(1, len(rep) + 1))
                rep.columns = ["#", "start [s]", "duration [s]", "energy [J]"]
                t = Table(f"replenishments_{n}", f"{n}: tank replenishments during tracking", rep,
                          "Each run of the pump switch S_p = 1; energy includes the motor's spin-down. "
                          f"Pre-charge before tracking: {fmt(m.get('init_time_s'))} s, "
                          f"{fmt(m.get('init_energy_J'))} J.")
                tables.append(t)
                doc.table(t)

    # ---------------- long horizons
    hpairs = [(b, v) for b, v in (("PTest5", "PTest5-Nm5"), ("PTest5", "PTest5-Nm6"),
                                 ("VTest6", "VTest6-Nm5"), ("VTest6", "VTest6-Nm6")) if v in runs]
    if hpairs:
        doc.h(2, "Long horizons beside the source's settings (SPEC 5.3)")
        rows = []
        for n in dict.fromkeys([x for p in hpairs for x in p]):
            if n not in runs:
                continue
            m = runs[n]["metrics"]
            c = m.get("config", {}).get("controller", {})
            rows.append([n, c.get("Nm"), c.get("Ndelta"), c.get("Np"), m["rmse_mm"], m["msse_mm"],
                         m["mos_mm"], m["energy_J"]["system"], m["solve_time_ms"]["median"],
                         m["solve_time_ms"]["max"], beyond_period(m), "yes" if m.get("stalled") else "no"])
        t = Table("long_horizon", "Source settings vs long-horizon variants",
                  pd.DataFrame(rows, columns=["test", "Nm", "Ndelta", "Np", "RMSE [mm]", "MSSE [mm]",
                                              "MOS [mm]", "system energy [J]", "solve median [ms]",
                                              "solve max [ms]", "beyond Ts", "stalled"]),
                  BEYOND_NOTE if any(r[-2] != "no" for r in rows) else "")
        tables.append(t)
        doc.table(t)

    # ---------------- controller comparison (SPEC 14; report/comparison.py)

    add_comparison_section(doc, out, tables, figs_dir)

    # ---------------- solve time
    rows = []
    for n in names:
        if n in runs:
            s = runs[n]["metrics"]["solve_time_ms"]
            c = runs[n]["metrics"].get("config", {}).get("controller", {})
            rows.append([n, c.get("Np"), c.get("solver"), s.get("median"), s.get("p99"), s.get("max"),
                         s.get("mean"), beyond_period(runs[n]["metrics"]), runs[n]["metrics"].get("wall_time_s")])
    if rows:
        doc.h(2, "Controller solve time")
        periods = sorted({_period_ms(runs[n]["metrics"]) for n in names if n in runs})
        budget = " / ".join(f"{p:g} ms" for p in periods)
        t = Table("solve_time", f"Solve time per control sample (real-time budget: the sample period Ts = {budget})",
                  pd.DataFrame(rows, columns=["test", "Np", "solver", "median [ms]", "p99 [ms]", "max [ms]",
                                              "mean [ms]", "beyond Ts", "run wall time [s]"]),
                  BEYOND_NOTE if any(r[-2] != "no" for r in rows) else "")
        tables.append(t)
        doc.table(t)
        doc.p("These are wall-clock times of each solve inside the simulation, measured while the "
              "experiments ran in parallel on all cores beside the plant simulations, so the maxima "
              "include pre-emption by the operating system. The real-time figures of SPEC 5.4 come "
              "from `pneumpc bench --json` on an otherwise idle machine (docs/controllers.md).")

    # ---------------- figures
    doc.h(2, "Test figures")
    doc.p("Each figure: position and setpoint (SSE windows shaded, red when flagged), tracking error, "
          "chamber pressures, motor speeds (DPC) or tank pressure with the pump's on-times (VC), and the "
          "commanded mode sequence.")
    for n in names:
        if n in runs and runs[n]["figure"] is not None:
            doc.img(runs[n]["figure"], f"{n}/{n}.png", f"{n}: {runs[n]['metrics'].get('description', '')}")

    # ---------------- parameters and assumptions
    doc.h(2, "Model parameters and assumptions in force")
    over = [f"**{n}**: " + ", ".join(f"`{o}`" for o in runs[n]["metrics"].get("overrides", []))
            for n in names if n in runs and runs[n]["metrics"].get("overrides")]
    if over:
        doc.p("Changes from the registry's settings:")
        doc.ul(over)
    else:
        doc.p("Every experiment ran with the registry's settings (no `--set` overrides).")
    t_par = params_table(runs, names)
    if t_par is not None:
        tables.append(t_par)
        doc.table(t_par)
    first = next((runs[n]["metrics"] for n in names if n in runs), None)
    if first is not None:
        doc.p("Metric rules: " + ", ".join(f"`{k} = {v}`" for k, v in first.get("metric_rules", {}).items())
              + " (docs/experiments.md).")

    for t in tables:
        t.frame.to_csv(tables_dir / f"{t.name}.csv", index=False)
    md_path, html_path = out / "report.md", out / "report.html"
    md_path.write_text(to_markdown(doc))
    html_path.write_text(to_html(doc, title))
    return {"md": md_path, "html": html_path, "tables": tables_dir, "figures": figs_dir}
