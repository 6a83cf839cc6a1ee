"""Synthetic closed-loop records with known answers (no plant, no controller)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from pneumpc.experiments.trajectory import standard_setpoint, trajectory_duration

TS = 0.01
COUNT = 3.175e-6  # one encoder count [m]


def series(y, *, n_patterns=0, mode=None, pump_on=None, e_pump=None, e_valve=None,
           pt=None, t_end=None, solve_ms=0.5):
    """A DataFrame with the closed loop's columns around the position ``y`` (callable of t or array)."""
    t_end = trajectory_duration(n_patterns) if t_end is None else t_end
    t = np.round(np.arange(0.0, t_end + TS / 2, TS), 10)
    yv = y(t) if callable(y) else np.asarray(y, float)
    n = t.size
    mode = np.ones(n, int) if mode is None else (mode(t) if callable(mode) else np.asarray(mode))
    e_pump = np.zeros(n) if e_pump is None else np.asarray(e_pump, float)
    e_valve = np.zeros(n) if e_valve is None else np.asarray(e_valve, float)
    return pd.DataFrame(
        {
            "t_s": t,
            "yd_m": standard_setpoint(t, n_patterns),
            "y_m": yv,
            "y_true_m": yv,
            "v_true_m_s": np.gradient(yv, TS),
            "pa_Pa": np.full(n, 2e5),
            "pb_Pa": np.full(n, 2e5),
            "pt_Pa": np.full(n, np.nan) if pt is None else np.asarray(pt, float),
            "n_a_rpm": np.zeros(n),
            "n_b_rpm": np.zeros(n),
            "mode": mode.astype(np.int64),
            "pump_on": (np.zeros(n) if pump_on is None else np.asarray(pump_on)).astype(np.int64),
            "e_pump_J": e_pump,
            "e_valve_J": e_valve,
            "e_system_J": e_pump + e_valve,
            "solve_ms": np.full(n, solve_ms),
            "fallback": [""] * n,
        }
    )


def lagged_response(n_patterns, tau=0.05, delay=0.05, offset=0.0):
    """A plausible tracking record: a quantised first-order lag of the setpoint."""
    t = np.round(np.arange(0.0, trajectory_duration(n_patterns) + TS / 2, TS), 10)
    yd = standard_setpoint(t, n_patterns)
    src = np.interp(t - delay, t, yd, left=0.0) + offset
    y = np.zeros_like(t)
    a = TS / tau
    for k in range(1, t.size):
        y[k] = y[k - 1] + a * (src[k] - y[k - 1])
    yq = np.round(y / COUNT) * COUNT
    moving = np.abs(np.gradient(yq)) > 0
    mode = np.where(moving, 2, 1)
    return t, yq, mode


class FakeResult:
    """Stands in for ClosedLoopResult: ``to_pandas()`` and the VC pre-charge attributes."""

    def __init__(self, df, circuit):
        self._df = df
        self.circuit = circuit
        self.init_time_s = 6.4 if circuit == "VC" else 0.0
        self.init_energy_J = 410.0 if circuit == "VC" else 0.0

    def to_pandas(self):
        return self._df.copy()


def fake_simulate(cfg, *, on_sample=None, on_precharge=None, stop_at=None):
    """A fake closed loop: lagged response, constant powers; calls ``on_sample`` per row.

    VC: ``on_precharge(6.4, 410.0)`` first, like the real closed loop when the
    tank pre-charge ends.
    """
    t, y, mode = lagged_response(cfg.n_patterns)
    n = t.size
    pt = np.linspace(2e5, 1.6e5, n) if cfg.circuit == "VC" else None
    pump_on = ((t % 20.0) > 18.0).astype(int) if cfg.circuit == "VC" else None
    p_pump = 5.0 if cfg.circuit == "DPC" else 0.0
    df = series(y, n_patterns=cfg.n_patterns, mode=mode, pt=pt, pump_on=pump_on,
                e_pump=np.cumsum(np.full(n, p_pump * TS) + (pump_on if pump_on is not None else 0) * TS * 100),
                e_valve=np.cumsum(np.full(n, 2.0 * TS)))
    if on_precharge is not None and cfg.circuit == "VC":
        on_precharge(6.4, 410.0)
    if on_sample is not None:
        for k, row in enumerate(df.to_dict("records")):
            if stop_at is not None and k == stop_at:
                raise KeyboardInterrupt
            on_sample(row)
    return FakeResult(df, cfg.circuit)
