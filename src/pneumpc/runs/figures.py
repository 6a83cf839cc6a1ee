"""Figures of the experiments: the thesis-style test figure and the long-test energy plot.

Plotting functions build a :class:`matplotlib.figure.Figure` directly (no
``pyplot``, no global state, safe in worker processes) and return it; they
never show anything. Units are converted to mm, kPa at this edge.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

__all__ = ["plot_test", "plot_cumulative_energy", "save_figure"]

_MODE_LABELS = ["M1", "M2", "M3", "M4", "M5"]


def _col(df: Any, name: str) -> np.ndarray:
    return np.asarray(df[name], dtype=float)


def plot_test(df: Any, metrics: Mapping[str, Any] | None = None, *, title: str = "",
              circuit: str | None = None) -> Figure:
    """The test figure: position & setpoint, error, pressures, speeds or tank, modes.

    Parameters
    ----------
    df : pandas.DataFrame
        The run's time series (closed-loop columns).
    metrics : mapping, optional
        The run's metrics; SSE windows are shaded and flags annotated.
    title : str
        Figure title.
    circuit : str, optional
        ``"DPC"`` or ``"VC"`` (default: taken from ``metrics``, else from
        whether ``pt_Pa`` holds numbers).

    Returns
    -------
    matplotlib.figure.Figure
    """
    t = _col(df, "t_s")
    if circuit is None:
        circuit = (metrics or {}).get("circuit") or (
            "VC" if np.isfinite(_col(df, "pt_Pa")).any() else "DPC"
        )
    fig = Figure(figsize=(9.0, 10.0), layout="constrained")
    ax = fig.subplots(5, 1, sharex=True, height_ratios=[3, 1.5, 2, 1.5, 1.2])
    y = _col(df, "y_m") * 1e3
    yd = _col(df, "yd_m") * 1e3
    ax[0].plot(t, yd, "k--", lw=1.0, label="setpoint $y_d$")
    ax[0].plot(t, y, "C0", lw=1.2, label="position $y$ (measured)")
    ax[0].set_ylabel("position [mm]")
    if metrics:
        for (a, b), flag in zip(metrics.get("sse_windows_s", []), metrics.get("sse_flags", [])):
            ax[0].axvspan(a, b, color="C2" if flag == "" else "C3", alpha=0.15, lw=0)
            if flag:
                ax[0].annotate(flag, (b, float(np.interp(b, t, yd))), textcoords="offset points",
                               xytext=(2, 6), fontsize=9, color="C3")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(t, y - yd, "C0", lw=1.0)
    ax[1].axhline(0.0, color="k", lw=0.5)
    ax[1].set_ylabel("error $y-y_d$ [mm]")
    ax[2].plot(t, _col(df, "pa_Pa") / 1e3, "C1", lw=1.0, label="$P_a$")
    ax[2].plot(t, _col(df, "pb_Pa") / 1e3, "C4", lw=1.0, label="$P_b$")
    ax[2].set_ylabel("chamber [kPa]")
    ax[2].legend(loc="upper right", fontsize=8)
    if circuit == "VC":
        ax[3].plot(t, _col(df, "pt_Pa") / 1e3, "C5", lw=1.0, label="$P_t$")
        ax[3].set_ylabel("tank [kPa]")
        on = _col(df, "pump_on") > 0.5
        if on.any():
            ax[3].fill_between(t, 0, 1, where=on, transform=ax[3].get_xaxis_transform(),
                               color="C3", alpha=0.15, lw=0, label="pump on")
        ax[3].legend(loc="upper right", fontsize=8)
    else:
        ax[3].plot(t, _col(df, "n_a_rpm"), "C1", lw=1.0, label="$n_a$")
        ax[3].plot(t, _col(df, "n_b_rpm"), "C4", lw=1.0, label="$n_b$")
        ax[3].set_ylabel("motor [RPM]")
        ax[3].legend(loc="upper right", fontsize=8)
    ax[4].step(t, _col(df, "mode"), where="post", color="k", lw=0.8)
    ax[4].set_yticks(range(1, 6), _MODE_LABELS)
    ax[4].set_ylim(0.5, 5.5)
    ax[4].set_ylabel("mode")
    ax[4].set_xlabel("time [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
    if metrics:
        e = metrics.get("energy_J", {})
        sub = (f"RMSE {metrics.get('rmse_mm', float('nan')):.2f} mm, "
               f"system energy {e.get('system', float('nan')):.1f} J")
        title = f"{title}  ({sub})" if title else sub
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def plot_cumulative_energy(curves: Mapping[str, Sequence[float]], *, marks: Sequence[int] = (),
                           title: str = "Cumulative system energy per working cycle") -> Figure:
    """Cumulative system energy after each completed working cycle, one line per circuit.

    Parameters
    ----------
    curves : mapping
        Label -> cumulative energy after cycles 1, 2, ... [J].
    marks : sequence of int
        Cycle numbers to mark (the saving table's N).
    """
    fig = Figure(figsize=(8.0, 4.5), layout="constrained")
    ax = fig.subplots()
    for i, (label, e) in enumerate(curves.items()):
        n = np.arange(1, len(e) + 1)
        ax.plot(n, e, "o-", ms=3, color=f"C{i}", label=label)
        for m in marks:
            if 1 <= m <= len(e):
                ax.plot([m], [e[m - 1]], "s", ms=6, mfc="none", color=f"C{i}")
    ax.set_xlabel("working cycles N")
    ax.set_ylabel("cumulative system energy [J]")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(title, fontsize=11)
    return fig


def save_figure(fig: Figure, path: Any, dpi: int = 110) -> None:
    """Write ``fig`` as PNG."""
    fig.savefig(path, dpi=dpi)
