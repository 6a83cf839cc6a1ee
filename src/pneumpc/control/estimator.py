"""The velocity estimator shared by the controllers and the fault detector (SPEC 3, 5.2, 20).

SPEC 3: "velocity is the backward difference ``(y[k] - y[k-1]) / Ts``".
What a rig adds to that formula lives here, once, instead of inside each
controller (DESIGN 6):

* the position is clamped into the stops first (D-C3): a reading a few mm
  beyond them (a sensor offset that :func:`pneumpc.signals.check_measurement`
  tolerates) would otherwise give negative chamber volumes in the model;
* after a rejected sample the difference spans the time since the last
  valid position, ``gap * Ts``, not ``Ts`` (D-C8); a finite position within
  :data:`pneumpc.signals.Y_MARGIN_M` of the stroke still serves as the next
  sample's previous position even when the sample as a whole was rejected;
* optionally no velocity *into* a stop (DVMPC's prediction, D-C3).

The estimator is a small state machine: :meth:`velocity` reads it (pure),
:meth:`accept` / :meth:`reject` advance it by one sample. DVMPC3P/DVMPC3V
and the SMC/PID baselines use it (their results are bit-identical to the
inline code it replaced, ``tests/control``), and so does the residual
generator of :mod:`pneumpc.diagnosis`.
"""

from __future__ import annotations

import math

from pneumpc.signals import Y_MARGIN_M

__all__ = ["VelocityEstimator"]


class VelocityEstimator:
    """Backward-difference velocity over the time since the last valid position.

    Parameters
    ----------
    Ts : float
        Sample period [s].
    y_min, y_max : float
        The stops [m]; positions are clamped into ``[y_min, y_max]``.
    zero_into_stops : bool
        Report 0 for a velocity pointing into a stop the position sits at
        (DVMPC's prediction, D-C3). The baselines keep the raw difference.
    y_margin : float
        A rejected sample's position still serves as the previous position
        if it is finite and within this distance of the stroke [m] (D-C8).
    """

    __slots__ = ("Ts", "y_min", "y_max", "zero_into_stops", "y_margin", "y_prev", "gap")

    def __init__(self, Ts: float, y_min: float, y_max: float, *, zero_into_stops: bool = True,
                 y_margin: float = Y_MARGIN_M) -> None:
        self.Ts = float(Ts)
        self.y_min = float(y_min)
        self.y_max = float(y_max)
        self.zero_into_stops = bool(zero_into_stops)
        self.y_margin = float(y_margin)
        self.reset()

    def reset(self) -> None:
        """No previous position: the next velocity is 0."""
        #: last valid (clamped) position [m]; NaN before the first
        self.y_prev = math.nan
        #: samples since :attr:`y_prev` was taken [-]
        self.gap = 1

    def clamp(self, y: float) -> float:
        """``y`` clamped into the stops [m]."""
        return min(max(y, self.y_min), self.y_max)

    def velocity(self, y: float) -> float:
        """Velocity [m/s] at a valid sample whose clamped position is ``y`` [m] (state unchanged)."""
        v = 0.0 if math.isnan(self.y_prev) else (y - self.y_prev) / (self.gap * self.Ts)
        if self.zero_into_stops and ((y <= self.y_min and v < 0.0) or (y >= self.y_max and v > 0.0)):
            v = 0.0
        return v

    def accept(self, y: float) -> None:
        """A valid sample with clamped position ``y`` [m]: it becomes the previous position."""
        self.y_prev = float(y)
        self.gap = 1

    def reject(self, y_raw: object) -> None:
        """A rejected sample with raw reading ``y_raw`` (any object; NaN, None allowed) [m].

        A finite reading within ``y_margin`` of the stroke still serves (clamped) as
        the previous position; otherwise the gap to the last valid one grows.
        """
        try:
            y = float(y_raw)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            y = math.nan
        if math.isfinite(y) and abs(y - self.clamp(y)) <= self.y_margin:
            self.accept(self.clamp(y))
        else:
            self.gap += 1

    def copy(self) -> "VelocityEstimator":
        """An independent copy (state included)."""
        c = VelocityEstimator(self.Ts, self.y_min, self.y_max,
                              zero_into_stops=self.zero_into_stops, y_margin=self.y_margin)
        c.y_prev, c.gap = self.y_prev, self.gap
        return c
