"""Setpoint trajectories of the experiments (SPEC 6.1).

The standard test: 0 until 0.25 s, a 30 mm step, dwell until 1.5 s, then
``n_patterns`` cycloidal patterns of 3 s each (rise 70 mm in 0.5 s, dwell
1 s, fall 70 mm in 0.5 s, dwell 1 s). Two patterns give the 7.5 s short
test, 29 the 88.5 s DPC long test, 40 the VC long test.

Besides the setpoint itself this module names the breakpoints the metrics
need (SPEC 7): every *move* (the step, then each cycloid) with the time its
dwell ends, and the SSE window of that dwell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pneumpc.errors import PneumpcConfigError

__all__ = [
    "cycloid",
    "standard_setpoint",
    "trajectory_duration",
    "moves",
    "Move",
    "cycle_end_times",
    "PATTERN_DURATION_S",
    "STEP_TIME_S",
    "FIRST_DWELL_END_S",
    "SSE_WINDOW_S",
    "SSE_WINDOW_GAP_S",
]

STEP_TIME_S = 0.25
STEP_HEIGHT_M = 0.030
FIRST_DWELL_END_S = 1.5
CYCLOID_HEIGHT_M = 0.070
CYCLOID_DURATION_S = 0.5
DWELL_S = 1.0
PATTERN_DURATION_S = 2 * (CYCLOID_DURATION_S + DWELL_S)  # one working cycle: 3 s
SSE_WINDOW_S = 0.3       # SPEC 7: the SSE window is 0.3 s long ...
SSE_WINDOW_GAP_S = 0.1   # ... and ends 0.1 s before its dwell ends


def _check_n(n_patterns: object) -> int:
    if isinstance(n_patterns, bool) or not isinstance(n_patterns, (int, np.integer)) or n_patterns < 0:
        raise PneumpcConfigError(f"n_patterns = {n_patterns!r} must be an integer >= 0")
    return int(n_patterns)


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
    return FIRST_DWELL_END_S + _check_n(n_patterns) * PATTERN_DURATION_S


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
    n_patterns = _check_n(n_patterns)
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


@dataclass(frozen=True)
class Move:
    """One move of the setpoint and the dwell that follows it (SPEC 6.1, 7).

    Attributes
    ----------
    index : int
        0 for the step, 1.. for the cycloids in order.
    kind : str
        ``"step"``, ``"rise"`` or ``"fall"``.
    start_s : float
        Time the setpoint starts to change [s].
    motion_end_s : float
        Time the setpoint reaches its new level [s] (the step: ``start_s``).
    dwell_end_s : float
        Time the dwell after the move ends [s].
    from_m, to_m : float
        Setpoint level before and after the move [m].
    """

    index: int
    kind: str
    start_s: float
    motion_end_s: float
    dwell_end_s: float
    from_m: float
    to_m: float

    @property
    def direction(self) -> int:
        """+1 for a move towards larger y, -1 towards smaller y."""
        return 1 if self.to_m > self.from_m else -1

    @property
    def sse_window(self) -> tuple[float, float]:
        """The SSE window ``[start, end]`` of this dwell [s] (SPEC 7): 0.3 s
        long, ending 0.1 s before the dwell ends."""
        end = self.dwell_end_s - SSE_WINDOW_GAP_S
        return (end - SSE_WINDOW_S, end)


def moves(n_patterns: int = 2) -> list[Move]:
    """The step and the ``2 * n_patterns`` cycloids of the standard setpoint.

    For the standard test (``n_patterns=2``) the dwells end at 1.5, 3.0,
    4.5, 6.0 and 7.5 s, so the SSE windows are 1.1-1.4, 2.6-2.9, 4.1-4.4,
    5.6-5.9 and 7.1-7.4 s (SPEC 7); long tests continue every 1.5 s.
    """
    n_patterns = _check_n(n_patterns)
    low, high = STEP_HEIGHT_M, STEP_HEIGHT_M + CYCLOID_HEIGHT_M
    out = [Move(0, "step", STEP_TIME_S, STEP_TIME_S, FIRST_DWELL_END_S, 0.0, low)]
    half = CYCLOID_DURATION_S + DWELL_S
    for j in range(2 * n_patterns):
        start = FIRST_DWELL_END_S + j * half
        rise = j % 2 == 0
        out.append(
            Move(
                j + 1,
                "rise" if rise else "fall",
                start,
                start + CYCLOID_DURATION_S,
                start + half,
                low if rise else high,
                high if rise else low,
            )
        )
    return out


def cycle_end_times(n_patterns: int) -> np.ndarray:
    """End time of each working cycle (one pattern) [s]: 4.5, 7.5, ..., 1.5 + 3 n."""
    n = _check_n(n_patterns)
    return FIRST_DWELL_END_S + PATTERN_DURATION_S * np.arange(1, n + 1, dtype=np.float64)
