"""Setpoint trajectories of the experiments (SPEC 6.1)."""

from __future__ import annotations

import math

import numpy as np

from pneumpc.errors import PneumpcConfigError

__all__ = ["cycloid", "standard_setpoint", "trajectory_duration", "PATTERN_DURATION_S"]

STEP_TIME_S = 0.25
STEP_HEIGHT_M = 0.030
FIRST_DWELL_END_S = 1.5
CYCLOID_HEIGHT_M = 0.070
CYCLOID_DURATION_S = 0.5
DWELL_S = 1.0
PATTERN_DURATION_S = 2 * (CYCLOID_DURATION_S + DWELL_S)  # one working cycle: 3 s


def cycloid(tau: np.ndarray | float, height: float, duration: float) -> np.ndarray | float:
    """Cycloidal rise ``s(tau) = h (tau/T - sin(2 pi tau/T) / (2 pi))`` (SPEC 6.1).

    Parameters
    ----------
    tau : numeric
        Time since the start of the move [s], clipped to [0, T].
    height : float
        Rise ``h`` [m] (negative for a fall).
    duration : float
        Move duration ``T`` [s].

    Returns
    -------
    numeric
        Displacement [m].
    """
    x = np.clip(np.asarray(tau, dtype=np.float64) / duration, 0.0, 1.0)
    s = height * (x - np.sin(2.0 * math.pi * x) / (2.0 * math.pi))
    return float(s) if np.ndim(s) == 0 else s


def trajectory_duration(n_patterns: int) -> float:
    """Length of a test with ``n_patterns`` cycloidal patterns [s] (1.5 s + 3 s each)."""
    return FIRST_DWELL_END_S + n_patterns * PATTERN_DURATION_S


def standard_setpoint(t: np.ndarray | float, n_patterns: int = 2) -> np.ndarray | float:
    """Setpoint ``yd(t)`` of SPEC 6.1 [m].

    0 until 0.25 s, a 30 mm step, dwell to 1.5 s, then ``n_patterns`` times:
    a 0.5 s cycloid up 70 mm (to 100 mm), dwell 1 s, a 0.5 s cycloid back to
    30 mm, dwell 1 s. After the last pattern the setpoint stays at 30 mm.

    Parameters
    ----------
    t : numeric
        Time [s].
    n_patterns : int
        Number of cycloidal patterns (2 for the standard 7.5 s test).

    Returns
    -------
    numeric
        Setpoint position [m].
    """
    if isinstance(n_patterns, bool) or not isinstance(n_patterns, (int, np.integer)) or n_patterns < 0:
        raise PneumpcConfigError(f"n_patterns = {n_patterns!r} must be an integer >= 0")
    tt = np.asarray(t, dtype=np.float64)
    yd = np.where(tt >= STEP_TIME_S, STEP_HEIGHT_M, 0.0)
    rel = tt - FIRST_DWELL_END_S
    k = np.floor(rel / PATTERN_DURATION_S)
    inside = (rel >= 0.0) & (k < n_patterns)
    phase = rel - k * PATTERN_DURATION_S
    up = cycloid(np.minimum(phase, CYCLOID_DURATION_S), CYCLOID_HEIGHT_M, CYCLOID_DURATION_S)
    t_down = phase - (CYCLOID_DURATION_S + DWELL_S)
    down = cycloid(np.clip(t_down, 0.0, CYCLOID_DURATION_S), -CYCLOID_HEIGHT_M, CYCLOID_DURATION_S)
    yd = np.where(inside, STEP_HEIGHT_M + up + down, yd)
    return float(yd) if yd.ndim == 0 else yd
