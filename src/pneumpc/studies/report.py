"""The self-contained ``report.html`` of a study or a tuning run (SPEC 12).

Three parts: the Pareto scatter of two objectives (every run, the front
joined, stalled and failed runs marked, the base configuration starred when
it is in the table), each study key's effect on each headline metric (one
panel per key and metric: every run as a dot, the mean per value as a
line), and the front as a table. Figures are embedded PNGs (base64).
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from pneumpc.studies.pareto import pareto_mask

__all__ = ["study_report", "EFFECT_METRICS"]

#: metrics whose dependence on each key the report plots
EFFECT_METRICS: tuple[str, ...] = ("rmse_mm", "msse_mm", "energy_system_J")
_LABEL = {"rmse_mm": "RMSE [mm]", "msse_mm": "MSSE [mm]", "energy_system_J": "system energy [J]",
          "mae_mm": "MAE [mm]", "mos_mm": "MOS [mm]"}


def _png(fig: Any) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _label(name: str) -> str:
    return _LABEL.get(name, name)


def _pareto_figure(df: pd.DataFrame, objectives: Sequence[str], front: pd.Series,
                   mark: pd.Series | None) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, y = objectives[0], objectives[1]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ok = (df["status"] == "complete") & ~df["stalled"].astype(bool)
    ax.scatter(df.loc[ok, x], df.loc[ok, y], s=14, c="0.6", label="runs")
    st = (df["status"] == "complete") & df["stalled"].astype(bool)
    if st.any():
        ax.scatter(df.loc[st, x], df.loc[st, y], s=22, marker="x", c="tab:red", label="stalled")
    f = df[front].sort_values(x)
    if len(f):
        ax.plot(f[x], f[y], "-o", c="tab:blue", ms=5, label="Pareto front")
    if mark is not None and mark.any():
        ax.scatter(df.loc[mark, x], df.loc[mark, y], s=160, marker="*", c="tab:orange",
                   edgecolors="k", zorder=5, label="base configuration")
    ax.set_xlabel(_label(x))
    ax.set_ylabel(_label(y))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _png(fig)


def _effects_figure(df: pd.DataFrame, keys: Sequence[str], metrics: Sequence[str]) -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in keys if k in df and df[k].nunique(dropna=True) > 1]
    if not keys:
        return None
    ok = df["status"] == "complete"
    fig, axes = plt.subplots(len(keys), len(metrics), figsize=(3.4 * len(metrics), 2.6 * len(keys)),
                             squeeze=False)
    for r, k in enumerate(keys):
        col = df.loc[ok, k]
        numeric = pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col)
        cats = None if numeric else sorted(col.astype(str).unique())
        xs = col.to_numpy(dtype=float) if numeric else np.array([cats.index(v) for v in col.astype(str)])
        for c, m in enumerate(metrics):
            ax = axes[r][c]
            ys = df.loc[ok, m].to_numpy(dtype=float)
            stalled = df.loc[ok, "stalled"].to_numpy(dtype=bool)
            ax.scatter(xs[~stalled], ys[~stalled], s=10, c="0.5")
            if stalled.any():
                ax.scatter(xs[stalled], ys[stalled], s=14, marker="x", c="tab:red")
            ux = np.unique(xs)
            means = [np.nanmean(ys[xs == u]) if np.any(np.isfinite(ys[xs == u])) else np.nan
                     for u in ux]
            if len(ux) <= 12:
                ax.plot(ux, means, "-", c="tab:blue")
            if cats is not None:
                many = len(cats) > 5
                ax.set_xticks(range(len(cats)), cats, fontsize=6 if many else 7,
                              rotation=70 if many else 20, ha="right" if many else "center")
            ax.set_xlabel(k, fontsize=8)
            ax.set_ylabel(_label(m), fontsize=8)
            ax.grid(alpha=0.3)
    fig.tight_layout()
    return _png(fig)


def _cell(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return "—"
        return f"{v:.4g}"
    return html.escape(str(v))


def _table_html(df: pd.DataFrame, cols: Sequence[str], limit: int = 200) -> str:
    cols = [c for c in cols if c in df]
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join("<tr>" + "".join(f"<td>{_cell(r[c])}</td>" for c in cols) + "</tr>"
                   for _, r in df.head(limit).iterrows())
    more = f"<p>({len(df) - limit} more rows in the table file)</p>" if len(df) > limit else ""
    return f"<table><tr>{head}</tr>{body}</table>{more}"


def study_report(df: pd.DataFrame, keys: Sequence[str], path: Path, *, title: str,
                 objectives: Sequence[str], summary: Mapping[str, Any],
                 feasible: pd.Series | None = None, mark: pd.Series | None = None) -> Path:
    """Write the study's ``report.html`` to ``path`` and return it.

    Parameters
    ----------
    df : DataFrame
        The results (or trials) table.
    keys : sequence of str
        The study keys (columns of ``df``).
    objectives : sequence of str
        The two (or more; the first two are plotted) objectives of the front.
    summary : mapping
        ``study.json`` content, shown as the header.
    feasible : Series of bool, optional
        Constraint satisfaction per row (tuning).
    mark : Series of bool, optional
        Rows to star (e.g. the published weights).
    """
    front = pareto_mask(df, objectives, feasible=feasible)
    parts = [f"<h1>{html.escape(title)}</h1>"]
    n_ok = int((df["status"] == "complete").sum())
    n_st = int(((df["status"] == "complete") & df["stalled"].astype(bool)).sum())
    parts.append(
        f"<p>{len(df)} runs: {n_ok} complete ({n_st} stalled), "
        f"{int((df['status'] == 'failed').sum())} failed. Front: {int(front.sum())} "
        f"non-dominated complete, non-stalled runs"
        f"{' that meet the constraints' if feasible is not None else ''}, minimising "
        f"{' and '.join(map(_label, objectives))}.</p>")
    parts.append("<details><summary>study.json</summary><pre>"
                 + html.escape(json.dumps(dict(summary), indent=1, default=str)) + "</pre></details>")
    if len(objectives) >= 2 and n_ok:
        parts.append("<h2>Pareto front</h2>")
        parts.append(f'<img src="{_pareto_figure(df, objectives, front, mark)}">')
    eff = _effects_figure(df, keys, EFFECT_METRICS) if n_ok else None
    if eff:
        parts.append("<h2>Effect of each key</h2><p>Dots: runs (red crosses stalled); line: "
                     "mean per value.</p>")
        parts.append(f'<img src="{eff}">')
    cols = list(keys) + list(dict.fromkeys([*objectives, "rmse_mm", "msse_mm", "mos_mm",
                                            "energy_system_J", "stalled", "status"]))
    parts.append("<h2>The front</h2>" + _table_html(df[front].sort_values(objectives[0]), cols))
    failed = df[df["status"] == "failed"]
    if len(failed):
        parts.append("<h2>Failed runs</h2>" + _table_html(failed, list(keys) + ["error"]))
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;}"
             "table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;"
             "padding:2px 6px;text-align:right}img{max-width:100%}")
    path.write_text(f"<!doctype html><html><head><meta charset='utf-8'><title>"
                    f"{html.escape(title)}</title><style>{style}</style></head><body>"
                    + "\n".join(parts) + "</body></html>")
    return path
