"""Setpoint trajectories of the experiments (SPEC 6.1).

The standard test: 0 until 0.25 s, a 30 mm step, dwell until 1.5 s, then
``n_patterns`` cycloidal patterns of 3 s each (rise 70 mm in 0.5 s, dwell
1 s, fall 70 mm in 0.5 s, dwell 1 s). Two patterns give the 7.5 s short
test, 29 the 88.5 s DPC long test, 40 the VC long test.

Idle time (SPEC 9, "idle time between cycles"): with ``idle_s > 0`` every
pattern is followed by an idle gap of ``idle_s`` seconds during which the
setpoint holds its last level (30 mm). A *working cycle* is then the 3 s
pattern plus its gap, so cycle ``i`` ends at ``1.5 + i (3 + idle_s)`` s and
a test with ``n`` patterns lasts ``1.5 + n (3 + idle_s)`` s. The dwells of
the moves keep their length (1 s after each cycloid ends, the step's until
1.5 s), so the SSE windows sit where they sit in a test without gaps,
relative to their move; the gap comes after the fall's dwell. ``idle_s =
0`` gives the standard trajectory bit for bit.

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
    "cycle_period",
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


def _check_idle(idle_s: object) -> float:
    if (isinstance(idle_s, bool) or not isinstance(idle_s, (int, float, np.integer, np.floating))
            or not math.isfinite(idle_s) or idle_s < 0):
        raise PneumpcConfigError(f"idle_s = {idle_s!r} must be a finite number of seconds >= 0")
    return float(idle_s)


def cycle_period(idle_s: float = 0.0) -> float:
    """Length of one working cycle [s]: the 3 s pattern plus the idle gap ``idle_s`` [s]."""
    return PATTERN_DURATION_S + _check_idle(idle_s)


def trajectory_duration(n_patterns: int, idle_s: float = 0.0) -> float:
    """Length of a test with ``n_patterns`` cycloidal patterns [s]: 1.5 s + (3 s + ``idle_s``) each.

    Parameters
    ----------
    n_patterns : int
        Number of working cycles.
    idle_s : float
        Idle gap after each pattern [s] (0: the standard test).
    """
    return FIRST_DWELL_END_S + _check_n(n_patterns) * cycle_period(idle_s)


def standard_setpoint(t: np.ndarray | float, n_patterns: int = 2,
                      idle_s: float = 0.0) -> np.ndarray | float:
    """Setpoint ``yd(t)`` of SPEC 6.1 [m].

    0 until 0.25 s, a 30 mm step, dwell to 1.5 s, then ``n_patterns`` times:
    a 0.5 s cycloid up 70 mm (to 100 mm), dwell 1 s, a 0.5 s cycloid back to
    30 mm, dwell 1 s. After the last pattern the setpoint stays at 30 mm.
    With ``idle_s > 0`` each pattern is followed by ``idle_s`` seconds at 30 mm.

    Parameters
    ----------
    t : numeric
        Time [s].
    n_patterns : int
        Number of cycloidal patterns (2 for the standard 7.5 s test).
    idle_s : float
        Idle gap after each pattern [s] (SPEC 9; 0 = the standard trajectory).

    Returns
    -------
    numeric
        Setpoint position [m].
    """
    n_patterns = _check_n(n_patterns)
    period = cycle_period(idle_s)  # 3.0 exactly without gaps: the standard arithmetic
    tt = np.asarray(t, dtype=np.float64)
    yd = np.where(tt >= STEP_TIME_S, STEP_HEIGHT_M, 0.0)
    rel = tt - FIRST_DWELL_END_S
    k = np.floor(rel / period)
    inside = (rel >= 0.0) & (k < n_patterns)
    phase = rel - k * period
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


def moves(n_patterns: int = 2, idle_s: float = 0.0) -> list[Move]:
    """The step and the ``2 * n_patterns`` cycloids of the standard setpoint.

    For the standard test (``n_patterns=2``) the dwells end at 1.5, 3.0,
    4.5, 6.0 and 7.5 s, so the SSE windows are 1.1-1.4, 2.6-2.9, 4.1-4.4,
    5.6-5.9 and 7.1-7.4 s (SPEC 7); long tests continue every 1.5 s.

    With idle gaps (``idle_s`` [s]) the moves of pattern ``p`` start
    ``p * idle_s`` later; every dwell keeps its 1 s, and the gap after a
    pattern belongs to no move (the fall's SSE window stays 0.4-0.1 s before
    the nominal end of its dwell, i.e. before the gap).
    """
    n_patterns = _check_n(n_patterns)
    idle = _check_idle(idle_s)
    low, high = STEP_HEIGHT_M, STEP_HEIGHT_M + CYCLOID_HEIGHT_M
    out = [Move(0, "step", STEP_TIME_S, STEP_TIME_S, FIRST_DWELL_END_S, 0.0, low)]
    half = CYCLOID_DURATION_S + DWELL_S
    for j in range(2 * n_patterns):
        start = FIRST_DWELL_END_S + j * half + (j // 2) * idle  # + 0.0: exact without gaps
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


def cycle_end_times(n_patterns: int, idle_s: float = 0.0) -> np.ndarray:
    """End time of each working cycle (one pattern and its idle gap) [s]:
    4.5, 7.5, ..., 1.5 + 3 n without gaps; ``1.5 + i (3 + idle_s)`` with them."""
    n = _check_n(n_patterns)
    return FIRST_DWELL_END_S + cycle_period(idle_s) * np.arange(1, n + 1, dtype=np.float64)
