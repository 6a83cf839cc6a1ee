"""The reproduction report: Markdown, self-contained HTML, CSV tables, PNG figures (SPEC 6, 7).

:func:`build_report` reads the run folders ``DIR/NAME/`` (``metrics.json``,
``timeseries.parquet``, ``NAME.png``) that :func:`pneumpc.experiments.runner.run_experiment`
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

import base64
import datetime as _dt
import html
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import pandas as pd

from pneumpc._version import __version__
from pneumpc.experiments.metrics import MetricRules, compute_metrics, energy_saving
from pneumpc.experiments.records import read_status

__all__ = ["build_report", "SAVING_CYCLES", "load_run"]

#: working cycles at which the saving is tabulated (SPEC 6.3)
SAVING_CYCLES: tuple[int, ...] = (1, 11, 13, 24, 26, 29)
COMPARE_CYCLES = 29


# --------------------------------------------------------------------------
# blocks and rendering
# --------------------------------------------------------------------------


@dataclass
class Table:
    name: str  # CSV file stem
    title: str
    frame: pd.DataFrame
    note: str = ""


@dataclass
class Doc:
    blocks: list[tuple[str, Any]] = field(default_factory=list)

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", (level, text)))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def ul(self, items: Iterable[str]) -> None:
        items = list(items)
        if items:
            self.blocks.append(("ul", items))

    def table(self, t: Table) -> None:
        self.blocks.append(("table", t))

    def img(self, path: Path, rel: str, caption: str) -> None:
        self.blocks.append(("img", (path, rel, caption)))


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        if v != v:
            return "—"
        a = abs(v)
        if a != 0 and (a < 1e-3 or a >= 1e5):
            return f"{v:.3g}"
        return f"{v:.3f}" if a < 100 else f"{v:.1f}"
    return str(v)


def _md(doc: Doc) -> str:
    out: list[str] = []
    for kind, x in doc.blocks:
        if kind == "h":
            out.append("#" * x[0] + " " + x[1])
        elif kind == "p":
            out.append(x)
        elif kind == "ul":
            out.append("\n".join(f"- {i}" for i in x))
        elif kind == "table":
            t: Table = x
            df = t.frame
            lines = [f"**{t.title}** (`tables/{t.name}.csv`)", ""]
            cols = [str(c) for c in df.columns]
            lines.append("| " + " | ".join(cols) + " |")
            lines.append("|" + "|".join("---" for _ in cols) + "|")
            for row in df.itertuples(index=False):
                lines.append("| " + " | ".join(_fmt(v).replace("|", "\\|") for v in row) + " |")
            if t.note:
                lines += ["", t.note]
            out.append("\n".join(lines))
        elif kind == "img":
            _, rel, cap = x
            out.append(f"![{cap}]({rel})\n\n*{cap}*")
    return "\n\n".join(out) + "\n"


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
table{border-collapse:collapse;margin:.5em 0 1.2em;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f0f0f0}td:first-child,th:first-child{text-align:left}
img{max-width:100%;border:1px solid #ddd}figure{margin:1em 0}figcaption{font-style:italic;color:#555}
code{background:#f4f4f4;padding:0 .2em}.note{color:#555;font-size:.9em}
"""


def _html(doc: Doc, title: str) -> str:
    out = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
           f"<style>{_CSS}</style></head><body>"]
    for kind, x in doc.blocks:
        if kind == "h":
            out.append(f"<h{x[0]}>{html.escape(x[1])}</h{x[0]}>")
        elif kind == "p":
            out.append(f"<p>{_inline(x)}</p>")
        elif kind == "ul":
            out.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in x) + "</ul>")
        elif kind == "table":
            t: Table = x
            rows = ["<tr>" + "".join(f"<th>{html.escape(str(c))}</th>" for c in t.frame.columns) + "</tr>"]
            for row in t.frame.itertuples(index=False):
                rows.append("<tr>" + "".join(f"<td>{html.escape(_fmt(v))}</td>" for v in row) + "</tr>")
            note = f"<p class='note'>{_inline(t.note)}</p>" if t.note else ""
            out.append(f"<p><b>{html.escape(t.title)}</b> <span class='note'>(tables/{t.name}.csv)</span></p>"
                       f"<table>{''.join(rows)}</table>{note}")
        elif kind == "img":
            path, _, cap = x
            try:
                data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
                src = f"data:image/png;base64,{data}"
                out.append(f"<figure><img src='{src}' alt='{html.escape(cap)}'>"
                           f"<figcaption>{html.escape(cap)}</figcaption></figure>")
            except OSError:
                out.append(f"<p class='note'>(figure missing: {html.escape(str(path))})</p>")
    out.append("</body></html>")
    return "\n".join(out)


def _inline(text: str) -> str:
    """Escape, then render `code` and **bold** spans."""
    import re

    s = html.escape(text)
    s = re.sub(r"`([^`]+)`", r"<code>\1</code>", s)
    s = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", s)
    return s


# --------------------------------------------------------------------------
# loading runs
# --------------------------------------------------------------------------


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


# --------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------


def _sse_cell(v: float | None, flag: str) -> str:
    return "#" if v is None else f"{v:.3f}{flag}"


def _sse_table(runs: dict[str, dict], names: Sequence[str], circuit: str) -> Table:
    rows = []
    nmax = max((len(runs[n]["metrics"]["sse_mm"]) for n in names), default=0)
    for n in names:
        m = runs[n]["metrics"]
        cells = [_sse_cell(v, f) for v, f in zip(m["sse_mm"], m["sse_flags"])]
        rows.append([n] + cells + [""] * (nmax - len(cells)) + [m["msse_mm"]])
    cols = ["test"] + [f"SSE{j + 1} [mm]" for j in range(nmax)] + ["MSSE [mm]"]
    return Table(f"sse_{circuit}", f"{circuit}: steady-state errors SSE_j (yd - y) and MSSE",
                 pd.DataFrame(rows, columns=cols),
                 "Flags: `*` settled late (window narrowed to its last 0.1 s), `**` leakage drift "
                 "with all valves closed, `+` both, `#` never reached steady state (no value; "
                 "stalled or never settled). Rules: docs/experiments.md.")


def _os_table(runs: dict[str, dict], names: Sequence[str], circuit: str) -> Table:
    rows = []
    nmax = max((len(runs[n]["metrics"]["os_mm"]) for n in names), default=0)
    for n in names:
        m = runs[n]["metrics"]
        rows.append([n] + list(m["os_mm"]) + [None] * (nmax - len(m["os_mm"])) + [m["mos_mm"]])
    cols = ["test"] + [f"OS{j + 1}{' step' if j == 0 else ''} [mm]" for j in range(nmax)] + ["MOS [mm]"]
    return Table(f"os_{circuit}", f"{circuit}: overshoot per move (step, then each cycloid) and MOS",
                 pd.DataFrame(rows, columns=cols))


def _position_table(runs: dict[str, dict], names: Sequence[str], circuit: str) -> Table:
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


def _energy_table(runs: dict[str, dict], names: Sequence[str], circuit: str) -> Table:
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


def _stall_lines(runs: dict[str, dict], names: Sequence[str]) -> list[str]:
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


# --------------------------------------------------------------------------
# the report
# --------------------------------------------------------------------------


def _truncated_metrics(run: dict, cycles: int) -> dict[str, Any] | None:
    """Metrics of a long run over its first ``cycles`` working cycles."""
    m = run["metrics"]
    ts = run["dir"] / "timeseries.parquet"
    if not ts.exists():
        return None
    df = pd.read_parquet(ts)
    rules = MetricRules(**m.get("metric_rules", {}))
    return compute_metrics(
        df, experiment=m["experiment"], circuit=m["circuit"], n_patterns=int(m["n_patterns"]),
        init_time_s=float(m.get("init_time_s") or 0.0), init_energy_J=float(m.get("init_energy_J") or 0.0),
        init_in_totals=bool(m.get("init_in_totals")), upto_cycles=cycles, rules=rules,
        idle_s=float((m.get("config") or {}).get("idle_s", 0.0) or 0.0),
    )


def build_report(out_dir: str | Path, names: Sequence[str], *, title: str = "pneumpc reproduction report",
                 info: dict[str, Any] | None = None, variant: str = "rig",
                 literal: Sequence[str] = ()) -> dict[str, Path]:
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

    Returns
    -------
    dict
        Paths of ``md``, ``html``, ``tables`` and ``figures``.
    """
    from pneumpc.experiments.figures import plot_cumulative_energy, save_figure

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
    for n in literal:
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

    # ---------------- headline
    headline: list[str] = []
    pairs = _long_pairs(runs)
    from pneumpc.experiments.fidelity_report import add_fidelity_sections, saving_line

    for pr in pairs:
        headline.append(pr["headline"])
        if pr["saving_rows"]:
            headline.append(saving_line(pr))
    for n in ("PTest5", "VTest6"):
        if n in runs:
            m = runs[n]["metrics"]
            headline.append(f"{n}: RMSE {m['rmse_mm']:.2f} mm, MSSE {_fmt(m['msse_mm'])} mm, "
                            f"system energy {m['energy_J']['system']:.1f} J"
                            + (" (**stalled**)" if m.get("stalled") else "") + ".")
    stall = _stall_lines(runs, [n for n in names if n in runs])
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
    add_fidelity_sections(doc, out, runs, tables, variant)

    # ---------------- per-circuit tables
    for circuit, label in (("DPC", "DPC with DVMPC3P"), ("VC", "VC with DVMPC3V")):
        short = [n for n in names if n in runs and runs[n]["metrics"]["circuit"] == circuit
                 and not runs[n]["metrics"].get("long")
                 and runs[n]["metrics"].get("config", {}).get("controller", {}).get("kind", "dvmpc") == "dvmpc"]
        if not short:
            continue
        doc.h(2, f"Parameter studies: {label}")
        for t in (_sse_table(runs, short, circuit), _os_table(runs, short, circuit),
                  _position_table(runs, short, circuit), _energy_table(runs, short, circuit)):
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
                "SSE [mm]": [_sse_cell(v, f) for v, f in zip(m["sse_mm"], m["sse_flags"])],
                "OS [mm]": m["os_mm"][: len(m["sse_mm"])]})))  # CSV only
            if m["circuit"] == "VC":
                rep = pd.DataFrame(m.get("replenishments") or [], columns=["start_s", "duration_s", "energy_J"])
                rep.insert(0, "#", range(1, len(rep) + 1))
                rep.columns = ["#", "start [s]", "duration [s]", "energy [J]"]
                t = Table(f"replenishments_{n}", f"{n}: tank replenishments during tracking", rep,
                          "Each run of the pump switch S_p = 1; energy includes the motor's spin-down. "
                          f"Pre-charge before tracking: {_fmt(m.get('init_time_s'))} s, "
                          f"{_fmt(m.get('init_energy_J'))} J.")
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
                         m["solve_time_ms"]["max"], "yes" if m.get("stalled") else "no"])
        t = Table("long_horizon", "Source settings vs long-horizon variants",
                  pd.DataFrame(rows, columns=["test", "Nm", "Ndelta", "Np", "RMSE [mm]", "MSSE [mm]",
                                              "MOS [mm]", "system energy [J]", "solve median [ms]",
                                              "solve max [ms]", "stalled"]))
        tables.append(t)
        doc.table(t)

    # ---------------- controller comparison (SPEC 14; experiments/comparison.py)
    from pneumpc.experiments.comparison import add_comparison_section

    add_comparison_section(doc, out, tables, figs_dir)

    # ---------------- solve time
    rows = []
    for n in names:
        if n in runs:
            s = runs[n]["metrics"]["solve_time_ms"]
            c = runs[n]["metrics"].get("config", {}).get("controller", {})
            rows.append([n, c.get("Np"), c.get("solver"), s.get("median"), s.get("p99"), s.get("max"),
                         s.get("mean"), runs[n]["metrics"].get("wall_time_s")])
    if rows:
        doc.h(2, "Controller solve time")
        t = Table("solve_time", "Solve time per control sample (real-time budget: 10 ms)",
                  pd.DataFrame(rows, columns=["test", "Np", "solver", "median [ms]", "p99 [ms]", "max [ms]",
                                              "mean [ms]", "run wall time [s]"]))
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
    t_par = _params_table(runs, names)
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
    md_path.write_text(_md(doc))
    html_path.write_text(_html(doc, title))
    return {"md": md_path, "html": html_path, "tables": tables_dir, "figures": figs_dir}


def _long_pairs(runs: dict[str, dict]) -> list[dict[str, Any]]:
    """Saving and comparison of each DPC/VC long-duration pair present in ``runs``."""
    from pneumpc.experiments.registry import LONG_PAIRS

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
        md = _truncated_metrics(d, cyc) or d["metrics"]
        mv = _truncated_metrics(v, cyc) or v["metrics"]
        comp = []
        for key, lab in (("rmse_mm", "RMSE [mm]"), ("mae_mm", "MAE [mm]"), ("msse_mm", "MSSE [mm]"),
                         ("mos_mm", "MOS [mm]"), ("sdsse_mm", "SDSSE [mm]")):
            comp.append([lab, _fmt(md.get(key)), _fmt(mv.get(key))])
        comp.append(["initial energy [J]", _fmt(0.0), _fmt(mv.get("init_energy_J"))])
        comp.append(["initialisation time [s]", _fmt(0.0), _fmt(mv.get("init_time_s"))])
        comp.append([f"system energy after {cyc} cycles [J]", _fmt((md["energy_by_cycle_J"] or [None])[-1]),
                     _fmt((mv["energy_by_cycle_J"] or [None])[-1])])
        comp.append(["mode switches", str(md["mode_switches"]), str(mv["mode_switches"])])
        comp.append(["SSE flagged # (of dwells)", f"{md['sse_flags'].count('#')} of {len(md['sse_flags'])}",
                     f"{mv['sse_flags'].count('#')} of {len(mv['sse_flags'])}"])
        out.append({"label": label, "dpc": nd, "vc": nv, "saving_rows": rows, "headline": head,
                    "note": note, "cycles": cyc,
                    "compare": pd.DataFrame(comp, columns=["metric", "DPC", "VC"], dtype=object)})
    return out


def _params_table(runs: dict[str, dict], names: Sequence[str]) -> Table | None:
    """Every model parameter and plant option of the first run, with unit and source."""
    from pneumpc.params import field_info, params_from_dict
    from pneumpc.plant.options import PlantOptions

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
