"""``pneumpc compare``: a few finished runs side by side (SPEC 17.3).

:func:`compare_runs` reads each run folder (:func:`~pneumpc.runs.export.load_finished_run`:
a folder that is not a finished run is an error naming it) and writes into
the output folder:

* ``overlay.png`` -- position with its setpoint, error, chamber pressures
  and modes of every run over time, one colour per run;
* ``energy.png`` -- cumulative system energy of every run over time;
* ``metrics.csv`` -- one row per run (:data:`METRIC_COLUMNS`);
* ``compare.html`` -- self-contained (both figures embedded as PNG data),
  the metrics table and the configuration keys in which the runs differ.

Runs are labelled by their folder name (made unique when two folders share
a name). Units are converted to mm, kPa at this edge (SPEC: SI inside).
"""

from __future__ import annotations

import base64
import html
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from pneumpc.errors import PneumpcInputError
from pneumpc.runs.export import FinishedRun, load_finished_run
from pneumpc.runs.records import check_writable

__all__ = ["compare_runs", "metrics_table", "config_differences", "plot_overlay", "plot_energy",
           "CompareResult", "METRIC_COLUMNS"]

#: the columns of ``metrics.csv`` after ``run``: (column, unit, where in metrics.json)
METRIC_COLUMNS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("experiment", "", ("experiment",)),
    ("circuit", "", ("circuit",)),
    ("variant", "", ("config", "variant")),
    ("rmse_mm", "mm", ("rmse_mm",)),
    ("mae_mm", "mm", ("mae_mm",)),
    ("msse_mm", "mm", ("msse_mm",)),
    ("mos_mm", "mm", ("mos_mm",)),
    ("energy_pump_J", "J", ("energy_J", "pump")),
    ("energy_valve_J", "J", ("energy_J", "valve")),
    ("energy_system_J", "J", ("energy_J", "system")),
    ("mode_switches", "", ("mode_switches",)),
    ("solve_p99_ms", "ms", ("solve_time_ms", "p99")),
    ("solve_max_ms", "ms", ("solve_time_ms", "max")),
    ("duration_s", "s", ("duration_s",)),
    ("stalled", "", ("stalled",)),
)


@dataclass(frozen=True)
class CompareResult:
    """What :func:`compare_runs` wrote and the table it holds."""

    out_dir: Path
    table: pd.DataFrame
    files: list[Path]


def _get(m: dict[str, Any], path: tuple[str, ...]) -> Any:
    node: Any = m
    for p in path:
        if not isinstance(node, dict):
            return None
        node = node.get(p)
    return node


def _labels(runs: Sequence[FinishedRun]) -> list[str]:
    out: list[str] = []
    for r in runs:
        label, k = r.name, 2
        while label in out:
            label, k = f"{r.name} ({k})", k + 1
        out.append(label)
    return out


def metrics_table(runs: Sequence[FinishedRun], labels: Sequence[str] | None = None) -> pd.DataFrame:
    """One row per run: ``run`` (its label), the :data:`METRIC_COLUMNS` and ``path``."""
    labels = list(labels) if labels is not None else _labels(runs)
    rows = []
    for label, r in zip(labels, runs):
        row: dict[str, Any] = {"run": label}
        for col, _unit, path in METRIC_COLUMNS:
            row[col] = _get(r.metrics, path)
        row["path"] = str(r.path)
        rows.append(row)
    return pd.DataFrame(rows)


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: d}


def config_differences(runs: Sequence[FinishedRun], labels: Sequence[str] | None = None) -> pd.DataFrame:
    """The configuration keys (dotted, as ``--set`` takes them) whose values differ between the
    runs: one row per key, one column per run (blank where a run's configuration lacks the key)."""
    labels = list(labels) if labels is not None else _labels(runs)
    flats = []
    for r in runs:
        cfg = dict(r.metrics.get("config") or {})
        for k in ("description", "overrides", "long"):
            cfg.pop(k, None)
        flats.append(_flat(cfg))
    keys = sorted(set().union(*flats)) if flats else []
    rows = []
    for k in keys:
        vals = [f.get(k) for f in flats]
        if any(repr(v) != repr(vals[0]) for v in vals[1:]):
            rows.append({"key": k, **{lab: v for lab, v in zip(labels, vals)}})
    return pd.DataFrame(rows, columns=["key", *labels])


def _col(df: pd.DataFrame, name: str) -> np.ndarray:
    if name not in df.columns:
        return np.full(len(df), np.nan)
    return np.asarray(pd.to_numeric(df[name], errors="coerce"), dtype=float)


def plot_overlay(runs: Sequence[FinishedRun], labels: Sequence[str]) -> Figure:
    """Position and setpoint, error, chamber pressures and modes of every run, one colour per run."""
    fig = Figure(figsize=(9.0, 9.5), layout="constrained")
    ax = fig.subplots(4, 1, sharex=True, height_ratios=[3, 1.6, 2, 1.4])
    for i, (label, r) in enumerate(zip(labels, runs)):
        df, c = r.timeseries, f"C{i % 10}"
        t = _col(df, "t_s")
        y, yd = _col(df, "y_m") * 1e3, _col(df, "yd_m") * 1e3
        ax[0].plot(t, yd, color=c, ls="--", lw=0.9, alpha=0.8)
        ax[0].plot(t, y, color=c, lw=1.2, label=label)
        ax[1].plot(t, y - yd, color=c, lw=1.0)
        ax[2].plot(t, _col(df, "pa_Pa") / 1e3, color=c, lw=1.0)
        ax[2].plot(t, _col(df, "pb_Pa") / 1e3, color=c, lw=1.0, ls=":")
        ax[3].step(t, _col(df, "mode") + 0.08 * (i - (len(runs) - 1) / 2), where="post", color=c, lw=0.8)
    ax[0].set_ylabel("position [mm]\n(dashed: setpoint)")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].axhline(0.0, color="k", lw=0.5)
    ax[1].set_ylabel("error $y-y_d$ [mm]")
    ax[2].set_ylabel("chamber [kPa]\n(solid $P_a$, dotted $P_b$)")
    ax[3].set_yticks(range(1, 6), ["M1", "M2", "M3", "M4", "M5"])
    ax[3].set_ylim(0.5, 5.5)
    ax[3].set_ylabel("mode")
    ax[3].set_xlabel("time [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.suptitle("Runs compared: " + ", ".join(labels), fontsize=11)
    return fig


def plot_energy(runs: Sequence[FinishedRun], labels: Sequence[str]) -> Figure:
    """Cumulative system energy (pump + valves) of every run over time."""
    fig = Figure(figsize=(8.0, 4.0), layout="constrained")
    ax = fig.subplots()
    for i, (label, r) in enumerate(zip(labels, runs)):
        df = r.timeseries
        ax.plot(_col(df, "t_s"), _col(df, "e_system_J"), color=f"C{i % 10}", lw=1.2, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("cumulative system energy [J]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def _png(fig: Figure, path: Path) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    data = buf.getvalue()
    path.write_bytes(data)
    return data


def _cell(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def _html_table(df: pd.DataFrame) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    body = "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in row) + "</tr>"
                   for row in df.itertuples(index=False))
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


_CSS = ("body{font-family:sans-serif;margin:2em;max-width:1100px}table{border-collapse:collapse;"
        "margin:1em 0;font-size:90%}th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}"
        "th{background:#f4f4f4}td:first-child,th:first-child{text-align:left}img{max-width:100%}")


def compare_runs(run_dirs: Sequence[str | Path], out_dir: str | Path) -> CompareResult:
    """Compare the finished runs in ``run_dirs``; write the files listed in the module docstring.

    Raises
    ------
    PneumpcInputError
        No run given, a folder that is not a finished run (named), or an
        output folder that cannot be written.
    """
    if not run_dirs:
        raise PneumpcInputError("give at least one run folder: pneumpc compare RUN_DIR... --out DIR")
    runs = [load_finished_run(d) for d in run_dirs]  # every folder checked before writing anything
    out = check_writable(out_dir)
    labels = _labels(runs)
    table = metrics_table(runs, labels)
    table.to_csv(out / "metrics.csv", index=False)
    diffs = config_differences(runs, labels)
    overlay = _png(plot_overlay(runs, labels), out / "overlay.png")
    energy = _png(plot_energy(runs, labels), out / "energy.png")
    units = {c: u for c, u, _ in METRIC_COLUMNS}
    shown = table.drop(columns=["path"]).rename(
        columns={c: f"{c} [{units[c]}]" if units.get(c) else c for c in table.columns})

    def img(data: bytes, alt: str) -> str:
        return f'<img alt="{alt}" src="data:image/png;base64,{base64.b64encode(data).decode()}">'

    folders = "".join(f"<li><b>{html.escape(lab)}</b>: {html.escape(str(r.path))}</li>"
                      for lab, r in zip(labels, runs))
    doc = (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>pneumpc compare</title>"
        f"<style>{_CSS}</style></head><body><h1>Runs compared</h1><ul>{folders}</ul>"
        f"<h2>Metrics</h2>{_html_table(shown)}"
        "<h2>Configuration keys that differ</h2>"
        + (_html_table(diffs) if len(diffs) else "<p>None: the runs have the same configuration.</p>")
        + f"<h2>Position, error, pressures, modes</h2>{img(overlay, 'overlay')}"
        f"<h2>Cumulative system energy</h2>{img(energy, 'energy')}"
        "<p>Files beside this page: metrics.csv, overlay.png, energy.png.</p></body></html>"
    )
    (out / "compare.html").write_text(doc, encoding="utf-8")
    files = [out / n for n in ("compare.html", "metrics.csv", "overlay.png", "energy.png")]
    return CompareResult(out, table, files)
