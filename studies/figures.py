"""Figures and tables of the built-in studies (docs/studies.md, SPEC 9, 12; issue 10).

Reads the study folders that the ``make study-*`` targets write (default
``results-studies/``), draws small PNGs into ``docs/figures/studies/`` and
prints the tables of docs/studies.md (Markdown) to stdout. Only the study
outputs are read (``results.parquet``, ``trials.parquet``, each run's
``metrics.json``); nothing is simulated here.

Usage::

    python studies/figures.py [--results results-studies] [--out docs/figures/studies]

Every figure is skipped (with a note on stderr) when its study folder is missing.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

DPI = 80
SETTINGS = ("PTest5", "VTest6", "PTest5-Nm5", "VTest6-Nm5")
STYLE = {"PTest5": ("tab:blue", "-"), "VTest6": ("tab:red", "-"),
         "PTest5-Nm5": ("tab:blue", "--"), "VTest6-Nm5": ("tab:red", "--")}
MISMATCH = (("mismatch-friction", "plant.friction_scale", "friction x"),
            ("mismatch-rod-leak", "plant.rod_leak_conductance", "rod leak x default"),
            ("mismatch-valve", "plant.valve_conductance_scale", "valve conductance x"),
            ("mismatch-pump", "plant.pump_flow_scale", "pump flow x"))
ROD_LEAK_DEFAULT = 5.0e-13
#: tune folder -> (title, base experiment whose nominal row marks the published weights)
FRONTS = (("front-dpc-nm3", "DPC, DVMPC3P, Nm 3 (PTest5)", "PTest5"),
          ("front-dpc-nm5", "DPC, DVMPC3P, Nm 5 (PTest5-Nm5)", "PTest5-Nm5"),
          ("front-vc-nm3", "VC, DVMPC3V, Nm 3 (VTest6)", "VTest6"))
DUTY_PAIRS = (("published settings (DPC-long / VC-long)", "DPC-long", "VC-long"),
              ("long horizon (DPC-long-Nm5 / VC-long-Nm5)", "DPC-long-Nm5", "VC-long-Nm5"))


def _note(msg: str) -> None:
    print(msg, file=sys.stderr)


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    _note(f"wrote {path} ({path.stat().st_size // 1024} KB)")


def _table(df: pd.DataFrame, key: str, label: str, scale: float = 1.0) -> str:
    """Markdown: one row per key value, RMSE / MSSE / energy per setting (s = stalled)."""
    vals = sorted(df[key].unique())
    head = f"| {label} | " + " | ".join(f"{s} RMSE / MSSE mm, E J" for s in SETTINGS
                                        if s in set(df["experiment"])) + " |"
    lines = [head, "|" + "---|" * (1 + sum(s in set(df["experiment"]) for s in SETTINGS))]
    for v in vals:
        cells = []
        for s in SETTINGS:
            r = df[(df["experiment"] == s) & (df[key] == v)]
            if r.empty:
                continue
            r = r.iloc[0]
            if r["status"] != "complete":
                cells.append("failed")
                continue
            ms = "-" if pd.isna(r["msse_mm"]) else f"{r['msse_mm']:.2f}"
            cells.append(f"{r['rmse_mm']:.2f} / {ms}, {r['energy_system_J']:.1f}"
                         + (" **stall**" if r["stalled"] else ""))
        lines.append(f"| {v / scale:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _sweep_axes(ax_r, ax_e, df: pd.DataFrame, key: str, xlabel: str, scale: float = 1.0) -> None:
    for s in SETTINGS:
        d = df[df["experiment"] == s].sort_values(key)
        if d.empty:
            continue
        c, ls = STYLE[s]
        x = d[key].to_numpy(float) / scale
        ax_r.plot(x, d["rmse_mm"], ls, color=c, marker="o", ms=3, label=s)
        ax_e.plot(x, d["energy_system_J"], ls, color=c, marker="o", ms=3, label=s)
        st = d[d["stalled"].astype(bool)]
        if len(st):
            ax_r.plot(st[key].to_numpy(float) / scale, st["rmse_mm"], "x", color="k", ms=7)
            ax_e.plot(st[key].to_numpy(float) / scale, st["energy_system_J"], "x", color="k", ms=7)
    ax_r.set_ylabel("RMSE [mm]")
    ax_e.set_yscale("log")  # VC totals carry the ~420 J tank pre-charge; DPC's are ~50 J
    ax_e.set_ylabel("system energy [J] (log)")
    ax_e.set_xlabel(xlabel)
    for a in (ax_r, ax_e):
        a.grid(alpha=0.3)


def payload(res: Path, out: Path) -> None:
    f = res / "payload" / "results.parquet"
    if not f.exists():
        return _note(f"skip payload: {f} missing")
    df = pd.read_parquet(f)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(5.5, 5.0), sharex=True)
    _sweep_axes(a1, a2, df, "plant.mass_scale", "plant mass / nominal (controller model: nominal)")
    a1.legend(fontsize=7, ncol=2)
    a1.set_title("Payload robustness (x = stalled)", fontsize=9)
    _save(fig, out / "payload.png")
    print("\n### payload (plant.mass_scale)\n")
    print(_table(df, "plant.mass_scale", "mass x"))


def seeds(res: Path) -> None:
    """Markdown: the spread of each metric over the noise seeds of the nominal settings."""
    f = res / "seeds" / "results.parquet"
    if not f.exists():
        return _note(f"skip seeds: {f} missing")
    df = pd.read_parquet(f)
    print("\n### seeds: nominal settings over 8 noise seeds (mean, std, min-max)\n")
    print("| setting | RMSE mm | MSSE mm | system energy J | stalled runs |")
    print("|---|---|---|---|---|")
    for s in SETTINGS:
        d = df[df["experiment"] == s]
        if d.empty:
            continue
        cells = []
        for k, fmt in (("rmse_mm", ".2f"), ("msse_mm", ".2f"), ("energy_system_J", ".1f")):
            v = d[k].astype(float)
            cells.append(f"{v.mean():{fmt}} +- {v.std(ddof=0):{fmt}} ({v.min():{fmt}}-{v.max():{fmt}})")
        print(f"| {s} | " + " | ".join(cells) + f" | {int(d['stalled'].astype(bool).sum())} of {len(d)} |")


def mismatch(res: Path, out: Path) -> None:
    have = [(d, k, lab) for d, k, lab in MISMATCH if (res / d / "results.parquet").exists()]
    if not have:
        return _note("skip mismatch: no mismatch-* study folder")
    fig, axes = plt.subplots(2, len(have), figsize=(2.7 * len(have), 4.6), sharey="row",
                             squeeze=False)
    for j, (d, key, lab) in enumerate(have):
        df = pd.read_parquet(res / d / "results.parquet")
        scale = ROD_LEAK_DEFAULT if key == "plant.rod_leak_conductance" else 1.0
        _sweep_axes(axes[0, j], axes[1, j], df, key, lab, scale)
        if key == "plant.rod_leak_conductance":
            axes[1, j].set_xscale("log")
            axes[0, j].set_xscale("log")
        if j:
            axes[0, j].set_ylabel("")
            axes[1, j].set_ylabel("")
        print(f"\n### {d} ({key})\n")
        print(_table(df, key, lab, scale))
    axes[0, 0].legend(fontsize=6)
    fig.suptitle("Plant/model mismatch (controllers keep the nominal model; x = stalled)",
                 fontsize=9)
    _save(fig, out / "mismatch.png")


def _published(res: Path, base: str) -> pd.Series | None:
    f = res / "payload" / "results.parquet"
    if not f.exists():
        return None
    df = pd.read_parquet(f)
    r = df[(df["experiment"] == base) & (df["plant.mass_scale"] == 1.0)]
    return r.iloc[0] if len(r) else None


def fronts(res: Path, out: Path) -> None:
    for folder, title, base in FRONTS:
        f = res / folder / "trials.parquet"
        if not f.exists():
            _note(f"skip {folder}: {f} missing")
            continue
        tr = pd.read_parquet(f)
        front = pd.read_csv(res / folder / "pareto.csv")
        ok = tr[tr["status"] == "complete"]
        feas = ok[ok["feasible"].astype(bool)]
        infeas = ok[~ok["feasible"].astype(bool)]
        fig, ax = plt.subplots(figsize=(5.0, 3.6))
        ax.plot(infeas["energy_system_J"], infeas["rmse_mm"], "o", color="0.75", ms=3,
                label=f"infeasible ({len(infeas)})")
        ax.plot(feas["energy_system_J"], feas["rmse_mm"], "o", color="tab:blue", ms=3,
                label=f"feasible ({len(feas)})")
        fr = front.sort_values("energy_system_J")
        ax.plot(fr["energy_system_J"], fr["rmse_mm"], "-o", color="tab:green", ms=4,
                label=f"Pareto front ({len(fr)})")
        pub = _published(res, base)
        if pub is not None:
            ax.plot([pub["energy_system_J"]], [pub["rmse_mm"]], "*", color="tab:red", ms=14,
                    label=f"published weights ({base})")
        ax.set_xlabel("system energy [J]")
        ax.set_ylabel("RMSE [mm]")
        ax.set_title(f"{title}: {len(tr)} trials, msse <= 1 mm, no stall", fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        _save(fig, out / f"{folder}.png")
        keys = [c for c in tr.columns if c.startswith("controller.")]
        print(f"\n### {folder}: front (feasible, non-dominated), {len(tr)} trials, "
              f"{len(feas)} feasible\n")
        print("| " + " | ".join(keys + ["energy J", "RMSE mm", "MSSE mm"]) + " |")
        print("|" + "---|" * (len(keys) + 3))
        for _, r in fr.iterrows():
            print("| " + " | ".join(f"{r[k]:.3g}" for k in keys)
                  + f" | {r['energy_system_J']:.1f} | {r['rmse_mm']:.2f} | {r['msse_mm']:.2f} |")
        if pub is not None:
            dom = fr[(fr["energy_system_J"] <= pub["energy_system_J"])
                     & (fr["rmse_mm"] <= pub["rmse_mm"])]
            print(f"\n- published ({base}): energy {pub['energy_system_J']:.1f} J, RMSE "
                  f"{pub['rmse_mm']:.2f} mm, MSSE {pub['msse_mm']:.2f} mm, stalled "
                  f"{bool(pub['stalled'])}; front points dominating it: {len(dom)}")
            if len(dom):
                best = dom.sort_values("energy_system_J").iloc[0]
                print(f"- least-energy dominating point: {best['energy_system_J']:.1f} J "
                      f"({1 - best['energy_system_J'] / pub['energy_system_J']:.0%} less), "
                      f"RMSE {best['rmse_mm']:.2f} mm")


def _metrics(res_dir: Path, row: pd.Series) -> dict:
    return json.loads((res_dir / row["run_dir"] / "metrics.json").read_text())


def _by_cycle(res_dir: Path, row: pd.Series) -> list[float]:
    return list(_metrics(res_dir, row).get("energy_by_cycle_J") or [])


def _duty_table(res: Path, folder: str, df: pd.DataFrame, dpc: str, vc: str, idles: list,
                c_refill: float) -> None:
    """Per idle time: both circuits' energy after the last cycle and what VC's is made of."""
    d = res / folder
    tight = res / "duty-cycle-noleak" / "results.parquet"
    tdf = pd.read_parquet(tight) if tight.exists() and folder == "duty-cycle" else None
    print("| idle s | DPC E J | VC E J | VC pump / valve J (tracking) | VC tank deficit kPa | "
          "VC E + deficit J | VC E, tight tank J | saving | saving, deficit counted | "
          "RMSE DPC / VC mm | stalled DPC / VC | VC refills |")
    print("|" + "---|" * 12)
    for idle in idles:
        rd = df[(df["experiment"] == dpc) & (df["idle_s"] == idle)].iloc[0]
        rv = df[(df["experiment"] == vc) & (df["idle_s"] == idle)].iloc[0]
        ed, ev = _by_cycle(d, rd)[-1], _by_cycle(d, rv)[-1]
        mv = _metrics(d, rv)
        deficit = float(mv.get("tank_pressure_drop_kPa") or 0.0)
        acc = ev + c_refill * deficit
        et = "-"
        if tdf is not None:
            rt = tdf[(tdf["experiment"] == vc) & (tdf["idle_s"] == idle)]
            if len(rt):
                et = f"{_by_cycle(res / 'duty-cycle-noleak', rt.iloc[0])[-1]:.1f}"
        print(f"| {idle:g} | {ed:.1f} | {ev:.1f} | {rv['energy_pump_J']:.1f} / "
              f"{rv['energy_valve_J']:.1f} | {deficit:.1f} | {acc:.1f} | {et} | "
              f"{1 - ed / ev:.1%} | {1 - ed / acc:.1%} | {rd['rmse_mm']:.2f} / {rv['rmse_mm']:.2f} | "
              f"{bool(rd['stalled'])} / {bool(rv['stalled'])} | "
              f"{len(mv.get('replenishments') or [])} |")
    print()


def duty_cycle(res: Path, out: Path, folder: str = "duty-cycle",
               what: str = "leaking VC tank, 2e-12 m^3/(s Pa)") -> None:
    d = res / folder
    f = d / "results.parquet"
    if not f.exists():
        return _note(f"skip {folder}: {f} missing")
    df = pd.read_parquet(f)
    idles = sorted(df["idle_s"].unique())
    pairs = [p for p in DUTY_PAIRS if {p[1], p[2]} <= set(df["experiment"])]
    # pump energy per kPa of tank pressure restored: the study's own replenishments,
    # each taken as a 150 -> 200 kPa refill (the SPEC 1 hysteresis)
    reps = [r["energy_J"] for _, row in df[df["experiment"].str.startswith("VC")].iterrows()
            for r in _metrics(d, row).get("replenishments") or []]
    if reps:
        c_refill = float(np.mean(reps)) / 50.0
        how = f"mean of {len(reps)} replenishments / 50 kPa"
    else:  # no refill in the study: the pre-charge's cost per kPa (atmosphere -> 200 kPa)
        m0 = _metrics(d, df[df["experiment"].str.startswith("VC")].iloc[0])
        c_refill = float(m0["init_energy_J"]) / (200.0 - 101.325)
        how = "no replenishment in the study: pre-charge energy / 98.7 kPa (a lower bound)"
    refill_note = f"Refill cost: {c_refill:.2f} J/kPa ({how}).\n"
    fig, axes = plt.subplots(1, len(pairs), figsize=(4.6 * len(pairs), 3.6), squeeze=False)
    print(f"\n### {folder}: saving 1 - E_DPC/E_VC after N cycles (VC pre-charge included)\n")
    print(refill_note)
    for j, (label, dpc, vc) in enumerate(pairs):
        grid = []
        for idle in idles:
            rd = df[(df["experiment"] == dpc) & (df["idle_s"] == idle)].iloc[0]
            rv = df[(df["experiment"] == vc) & (df["idle_s"] == idle)].iloc[0]
            ed, ev = _by_cycle(d, rd), _by_cycle(d, rv)
            n = min(len(ed), len(ev))
            grid.append([1.0 - ed[i] / ev[i] if ev[i] > 0 else math.nan for i in range(n)])
        n = min(len(g) for g in grid)
        z = np.array([g[:n] for g in grid]) * 100.0
        ax = axes[0, j]
        im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis", vmin=0.0, vmax=100.0,
                       extent=(0.5, n + 0.5, -0.5, len(idles) - 0.5))
        for a, idle in enumerate(idles):
            for c in range(n):
                ax.text(c + 1, a, f"{z[a, c]:.1f}", ha="center", va="center", fontsize=6,
                        color="w" if z[a, c] < 60.0 else "k")
        ax.set_yticks(range(len(idles)), [f"{i:g}" for i in idles])
        ax.set_xticks(range(1, n + 1))
        ax.set_xlabel("completed working cycles N")
        ax.set_ylabel("idle gap after each cycle [s]")
        ax.set_title(label, fontsize=8)
        fig.colorbar(im, ax=ax, label="saving 1 - E_DPC/E_VC [%]")
        print(f"{label}:\n")
        print("| idle s | " + " | ".join(f"N={c + 1}" for c in range(n)) + " |")
        print("|" + "---|" * (n + 1))
        for a, idle in enumerate(idles):
            print(f"| {idle:g} | " + " | ".join(f"{z[a, c]:.1f} %" for c in range(n)) + " |")
        print()
        _duty_table(res, folder, df, dpc, vc, idles, c_refill)
    fig.suptitle(f"Duty cycle: DPC saving over VC ({what})", fontsize=9)
    _save(fig, out / f"{folder}.png")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, default=Path("results-studies"))
    ap.add_argument("--out", type=Path, default=Path("docs/figures/studies"))
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    seeds(a.results)
    payload(a.results, a.out)
    mismatch(a.results, a.out)
    fronts(a.results, a.out)
    duty_cycle(a.results, a.out)
    duty_cycle(a.results, a.out, "duty-cycle-thermal", "thermal plant: the tank leaks and cools")
    return 0


if __name__ == "__main__":
    sys.exit(main())
