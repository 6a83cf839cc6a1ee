"""Controller comparison: DVMPC against the SMC, PID-PWM (SPEC 14) and conventional MPC (SPEC 19) baselines.

* :data:`COMPARED` -- per circuit, the controllers compared: DVMPC with the
  published settings (PTest5 / VTest6) and with the long horizon
  (PTest5-Nm5 / VTest6-Nm5), and the two baselines;
* :func:`payload_configs` -- the payload-robustness runs: the plant's moving
  mass M set to each of :data:`PAYLOAD_FACTORS` times the nominal mass with the
  plant-only mismatch ``plant.mass_scale`` (every controller keeps its nominal
  model; ``params.geometry.M`` would change the controller's model too),
  standard 7.5 s trajectory; the nominal mass reuses the main run. ``pneumpc
  reproduce`` runs them (folders ``payload_NAME_x<factor>``);
* :func:`add_comparison_section` -- the report section "Controller
  comparison": the metrics table, the payload table and figure, and the
  findings, written from the measured numbers (so they cannot drift);
* :func:`choose_gains` -- the tuning rule applied to a study's
  ``results.parquet`` (the same for every baseline, docs/baselines.md);
  ``python -m pneumpc.report.comparison choose DIR`` prints the row.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from pneumpc.report.doc import Table
from pneumpc.report.tables import load_run

__all__ = ["COMPARED", "PAYLOAD_FACTORS", "payload_name", "payload_configs", "is_payload",
           "add_comparison_section", "choose_gains", "plot_payload", "MSSE_MAX_MM", "RMSE_TIE_MM"]

#: per circuit: (label, registry name), DVMPC first
COMPARED: dict[str, tuple[tuple[str, str], ...]] = {
    "DPC": (("DVMPC published (PTest5)", "PTest5"), ("DVMPC long horizon (PTest5-Nm5)", "PTest5-Nm5"),
            ("SMC", "DPC-SMC"), ("PID-PWM", "DPC-PID"),
            ("conventional MPC", "DPC-MPC")),   # SPEC 19, issue 20
    "VC": (("DVMPC published (VTest6)", "VTest6"), ("DVMPC long horizon (VTest6-Nm5)", "VTest6-Nm5"),
           ("SMC", "VC-SMC"), ("PID-PWM", "VC-PID"),
           ("conventional MPC", "VC-MPC")),     # SPEC 19, issue 20
}
#: plant moving masses of the payload study, as factors of the nominal mass ``params.geometry.M``
#: [-] (SPEC 14: 0.5-2x nominal; the calibrated nominal is 0.641 kg, D-K3)
PAYLOAD_FACTORS: tuple[float, ...] = (0.5, 0.75, 1.0, 1.5, 2.0)
#: the tuning rule's bound on MSSE [mm] (the issue's 2 mm acceptance bound less a 0.5 mm margin)
#: and its RMSE tie width [mm] (docs/baselines.md)
MSSE_MAX_MM = 1.5
RMSE_TIE_MM = 0.2
_PREFIX = "payload_"


def payload_name(name: str, factor: float) -> str:
    """Run-folder name of experiment ``name`` with the plant mass ``factor`` x nominal [-]."""
    return f"{_PREFIX}{name}_x{factor:g}"


def is_payload(name: str) -> bool:
    """True for a payload-study run name (:func:`payload_name`)."""
    return str(name).startswith(_PREFIX)


def payload_configs(names: Sequence[str] | None = None) -> list[Any]:
    """The payload-robustness configurations (off-nominal masses only; nominal = the main run).

    Each is the registry experiment with ``plant.mass_scale`` set to a factor of
    :data:`PAYLOAD_FACTORS` other than 1 (``M_nominal = params.geometry.M``): the plant
    is heavier or lighter, the controller's model is not.
    """
    from pneumpc.experiments.config import apply_overrides
    from pneumpc.experiments.registry import get_experiment

    chosen = list(names) if names is not None else [n for c in COMPARED.values() for _, n in c]
    out = []
    for n in chosen:
        base = get_experiment(n)
        m0 = float(base.params.geometry.M)
        for f in PAYLOAD_FACTORS:
            if math.isclose(f, 1.0):
                continue
            cfg = apply_overrides(base, {"plant.mass_scale": f})
            out.append(dataclasses.replace(
                cfg, name=payload_name(n, f),
                description=f"{base.name} with the plant's moving mass {f:g} x {m0:.3g} kg "
                            f"(plant.mass_scale = {f:g}); the controller keeps its nominal model "
                            "(SPEC 14)"))
    return out


# --------------------------------------------------------------------------
# the tuning rule
# --------------------------------------------------------------------------


def choose_gains(results: pd.DataFrame, *, msse_max_mm: float = MSSE_MAX_MM,
                 rmse_tie_mm: float = RMSE_TIE_MM) -> pd.Series:
    """The row a tuning study chooses (one rule for every baseline, docs/baselines.md).

    Feasible rows: ``status == "complete"``, ``stalled`` false,
    ``unsettled_dwells == 0`` (every move made and settled) and
    ``msse_mm <= msse_max_mm``. Among them the least ``rmse_mm`` wins; rows
    within ``rmse_tie_mm`` of it tie, and the tie goes to the least
    ``energy_system_J``.

    Raises
    ------
    ValueError
        If no row is feasible (the message says how many rows were read).
    """
    df = results
    ok = df[(df["status"] == "complete") & (~df["stalled"].astype(bool))
            & (df["unsettled_dwells"] == 0) & (df["msse_mm"] <= msse_max_mm)]
    if ok.empty:
        raise ValueError(f"no feasible row among {len(df)}: none made every move with "
                         f"MSSE <= {msse_max_mm} mm; widen the study's ranges")
    best = float(ok["rmse_mm"].min())
    tied = ok[ok["rmse_mm"] <= best + rmse_tie_mm]
    return tied.sort_values(["energy_system_J", "rmse_mm"], kind="stable").iloc[0]


# --------------------------------------------------------------------------
# the report section
# --------------------------------------------------------------------------


def _unsettled(m: dict) -> int:
    return sum(1 for f in m.get("sse_flags", []) if f == "#")


def _row(label: str, name: str, m: dict) -> list[Any]:
    return [label, name, m["rmse_mm"], m["mae_mm"], m["msse_mm"], m["mos_mm"], m["energy_J"]["system"],
            m.get("switches_per_s"), f"{_unsettled(m)} of {len(m.get('sse_flags', []))}"]


_COLS = ["controller", "test", "RMSE [mm]", "MAE [mm]", "MSSE [mm]", "MOS [mm]", "system energy [J]",
         "mode switches/s", "dwells not reached (#)"]


def plot_payload(rows: pd.DataFrame) -> Any:
    """RMSE and system energy against the plant mass, one panel column per circuit.

    ``rows``: long-form payload table (columns ``circuit, controller, M_factor,
    rmse_mm, energy_J, stalled``). A run that did not make every move is
    drawn with an open marker. Returns the figure (never shown).
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 6.5), layout="constrained")
    ax = fig.subplots(2, 2, sharex=True)
    for j, circuit in enumerate(("DPC", "VC")):
        sub = rows[rows["circuit"] == circuit]
        for i, (label, _) in enumerate(COMPARED[circuit]):
            r = sub[sub["controller"] == label].sort_values("M_factor")
            if r.empty:
                continue
            for k, col in enumerate(("rmse_mm", "energy_J")):
                ax[k, j].plot(r["M_factor"], r[col], "-", color=f"C{i}", lw=1.2, label=label)
                bad = r["stalled"].astype(bool).to_numpy()
                ax[k, j].plot(r["M_factor"][~bad], r[col][~bad], "o", color=f"C{i}")
                ax[k, j].plot(r["M_factor"][bad], r[col][bad], "o", mfc="white", color=f"C{i}")
        ax[0, j].set_title(f"{circuit}: plant mass / nominal (controllers keep the nominal model)")
        ax[0, j].set_ylabel("RMSE [mm]")
        ax[1, j].set_ylabel("system energy [J]")
        ax[1, j].set_xlabel("plant moving mass M / nominal [-]")
        if ax[0, j].get_legend_handles_labels()[0]:  # a circuit with no runs has no legend
            ax[0, j].legend(fontsize=8, loc="best")
    return fig


def _is_baseline(name: str) -> bool:
    from pneumpc.experiments.registry import BASELINES

    return name in BASELINES


def _finding_lines(runs: dict[str, dict]) -> list[str]:
    """Where each DVMPC setting loses to a baseline, metric by metric, from the numbers."""
    lines = []
    metrics = (("rmse_mm", "RMSE", "mm"), ("mae_mm", "MAE", "mm"), ("msse_mm", "MSSE", "mm"),
               ("mos_mm", "MOS", "mm"), ("energy", "system energy", "J"),
               ("switches_per_s", "mode switches per second", "/s"))

    def val(m: dict, key: str) -> float | None:
        v = m["energy_J"]["system"] if key == "energy" else m.get(key)
        return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)

    for circuit, comp in COMPARED.items():
        dv = [(lab, n) for lab, n in comp if not _is_baseline(n)]
        bl = [(lab, n) for lab, n in comp if _is_baseline(n)]
        if not any(n in runs for _, n in bl):
            continue
        for dlab, dn in dv:
            if dn not in runs:
                continue
            md = runs[dn]["metrics"]
            if md.get("stalled"):
                ok = [f"{bn}" for _, bn in bl if bn in runs and not runs[bn]["metrics"].get("stalled")]
                lines.append(f"**{circuit}, {dn} stalled** (did not make every move)"
                             + (f"; {', '.join(ok)} made every move, so DVMPC loses outright here."
                                if ok else "."))
                continue
            losses = []
            for blab, bn in bl:
                if bn not in runs:
                    continue
                mb = runs[bn]["metrics"]
                if mb.get("stalled"):
                    continue
                for key, name, unit in metrics:
                    a, b = val(md, key), val(mb, key)
                    if a is not None and b is not None and b < a:
                        losses.append(f"{name} {a:.3g} {unit} vs {blab} {b:.3g} {unit}")
            if losses:
                lines.append(f"**{circuit}, {dn} loses** on: " + "; ".join(losses) + ".")
            else:
                lines.append(f"{circuit}, {dn} is at least as good as every baseline that made every "
                             "move on every metric of the table.")
    return lines


def add_comparison_section(doc: Any, out_dir: Path, tables: list, figs_dir: Path) -> None:
    """Append the "Controller comparison" section (SPEC 14) to report ``doc``.

    Reads the compared runs ``out_dir/NAME`` and the payload runs
    ``out_dir/payload_NAME_x<factor>``; adds its tables to ``tables`` (written
    as CSV by the report) and its figure to ``figs_dir``. Nothing is added
    unless a baseline run is present (``--quick`` runs none).
    """
    from pneumpc.runs.figures import save_figure

    names = [n for c in COMPARED.values() for _, n in c]
    runs = {}
    for n in names:
        r = load_run(out_dir, n)
        if r is not None and r["metrics"] is not None:
            runs[n] = r
    if not any(_is_baseline(n) for n in runs):
        return  # e.g. --quick: DVMPC alone is no comparison
    doc.h(2, "Controller comparison (SPEC 14)")
    first = next(iter(runs.values()))["metrics"]
    variant = first.get("config", {}).get("variant", "?")
    doc.p("DVMPC with the published settings and with the long horizon against the baselines of "
          "docs/baselines.md (sliding-mode control with discrete modes, PID with PWM valve switching, "
          "and the conventional continuous-input MPC of SPEC 19), "
          "on the same plant, trajectory (standard 7.5 s test) and metrics. The baselines' gains were "
          "chosen by the studies `studies/tune-*.toml` with one rule for all of them: every move made and "
          f"settled, MSSE <= {MSSE_MAX_MM:g} mm, then the least RMSE, energy breaking ties within "
          f"{RMSE_TIE_MM:g} mm. The DVMPC rows are whatever the default configuration (variant "
          f"`{variant}`) does at the time of this report.")
    rows = []
    for circuit, comp in COMPARED.items():
        for lab, n in comp:
            if n in runs:
                rows.append([circuit] + _row(lab, n, runs[n]["metrics"]))
    t = Table("controller_comparison", "Controllers on the nominal plant (standard 7.5 s test)",
              pd.DataFrame(rows, columns=["circuit"] + _COLS),
              "VC energies include the tank pre-charge (SPEC 7). Mode switches per second: changes of the "
              "commanded mode. `#`: a dwell whose setpoint was never reached (stall) or never settled.")
    tables.append(t)
    doc.table(t)
    findings = _finding_lines(runs)
    if findings:
        doc.p("Where DVMPC loses (read from the table above; a baseline that did not make every move "
              "is not counted as beating anything):")
        doc.ul(findings)

    # payload robustness
    long_rows = []
    for circuit, comp in COMPARED.items():
        for lab, n in comp:
            for mkg in PAYLOAD_FACTORS:
                nn = n if math.isclose(mkg, 1.0) else payload_name(n, mkg)
                r = runs.get(n) if nn == n else load_run(out_dir, nn)
                if r is None or r.get("metrics") is None:
                    continue
                m = r["metrics"]
                long_rows.append([circuit, lab, n, mkg, m["rmse_mm"], m["msse_mm"], m["mos_mm"],
                                  m["energy_J"]["system"], bool(m.get("stalled")), _unsettled(m)])
    if not long_rows:
        doc.p("(No payload-robustness runs in this folder: `pneumpc reproduce` without `--quick` makes them.)")
        return
    lf = pd.DataFrame(long_rows, columns=["circuit", "controller", "test", "M_factor", "rmse_mm", "msse_mm",
                                          "mos_mm", "energy_J", "stalled", "unsettled_dwells"])
    doc.h(3, "Payload robustness: plant mass 0.5-2x nominal, every controller keeping its nominal model")
    doc.p("The plant's moving mass is changed with the plant-only mismatch `plant.mass_scale`; every "
          "controller's model (the prediction models of DVMPC and of the conventional MPC; SMC and PID "
          "have no model of the mass) stays nominal. Cells: RMSE [mm] / MSSE [mm]; `stalled` where a move was not made.")
    for circuit in ("DPC", "VC"):
        sub = lf[lf["circuit"] == circuit]
        if sub.empty:
            continue
        cells = []
        for lab, n in COMPARED[circuit]:
            r = sub[sub["controller"] == lab]
            row = [lab]
            for mkg in PAYLOAD_FACTORS:
                x = r[np.isclose(r["M_factor"], mkg)]
                if x.empty:
                    row.append("—")
                    continue
                x = x.iloc[0]
                msse = "#" if x["msse_mm"] is None or (isinstance(x["msse_mm"], float) and math.isnan(x["msse_mm"])) \
                    else f"{x['msse_mm']:.2f}"
                row.append(f"{x['rmse_mm']:.2f} / {msse}" + (" stalled" if x["stalled"] else ""))
            cells.append(row)
        t = Table(f"payload_{circuit}", f"{circuit}: RMSE / MSSE against the plant mass",
                  pd.DataFrame(cells, columns=["controller"] + [f"M = {m:g} x nominal" for m in PAYLOAD_FACTORS]))
        tables.append(t)
        doc.table(t)
    tables.append(Table("payload_robustness", "Payload robustness, every run", lf))  # CSV only
    fig_path = figs_dir / "payload_robustness.png"
    save_figure(plot_payload(lf), fig_path)
    doc.img(fig_path, "figures/payload_robustness.png",
            "RMSE and system energy against the plant's moving mass (open marker: a move not made)")
    worst = []
    for (circuit, lab), g in lf.groupby(["circuit", "controller"], sort=False):
        made = g[~g["stalled"]]
        stalled = sorted(g[g["stalled"]]["M_factor"].tolist())
        s = f"{circuit} {lab}: RMSE {made['rmse_mm'].min():.2f}-{made['rmse_mm'].max():.2f} mm" if not made.empty \
            else f"{circuit} {lab}: no mass where every move was made"
        if stalled:
            s += f"; stalled at M = {', '.join(f'{m:g}' for m in stalled)} x nominal"
        worst.append(s + ".")
    doc.ul(worst)


def _main(argv: Sequence[str]) -> int:
    if len(argv) != 2 or argv[0] != "choose":
        print("usage: python -m pneumpc.report.comparison choose STUDY_DIR", file=sys.stderr)
        return 2
    df = pd.read_parquet(Path(argv[1]) / "results.parquet")
    try:
        row = choose_gains(df)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    keys = [c for c in df.columns if "." in c]
    print(f"{argv[1]}: chosen by the rule of docs/baselines.md from {len(df)} runs:")
    for k in keys:
        print(f"  {k} = {row[k]!r}")
    for k in ("rmse_mm", "mae_mm", "msse_mm", "mos_mm", "energy_system_J", "switches_per_s"):
        print(f"  {k}: {row[k]:.4g}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(_main(sys.argv[1:]))
