"""Sliding-mode control with discrete valve modes, for DPC and VC (SPEC 14).

Control law (docs/baselines.md), every sample t_k:

1. reference ``r = yd(t_k + lookahead Ts)``, error ``e = r - y`` [m], error
   rate ``edot = rdot - v`` [m/s] (``v`` the backward difference of the
   measured position, ``rdot`` the forward difference of the setpoint);
2. optional integral ``I += e Ts``, clamped so ``|lam_i I| <= integral_limit``;
3. sliding variable ``s = tau_a eddot + edot + lam e + lam_i I`` [m/s]
   (``eddot = rddot - a``); on the surface ``s = 0`` with ``tau_a = 0`` the
   error decays as ``exp(-lam t)``;
4. the mode from the sign and size of ``s``, as a signed strength level
   ``l`` in -2..2 (after Hodgson, Le, Tavakoli and Pham 2012: the weakest
   mode that restores the sliding condition ``s ds/dt < 0``):

   * **boundary layer with hysteresis**: hold (``l = 0``, M1) until
     ``|s| > boundary_out``; an active level returns to hold when
     ``|s| < boundary_in`` (``boundary_in <= boundary_out``);
   * leaving hold, or when ``s`` changes sign outside the layer, the level
     is ``sign(s) * 1`` (weak), or ``sign(s) * 2`` (strong) if
     ``|s| > strong_above``;
   * hysteresis in time: hold, once entered from an active level, is
     kept for ``rest_samples`` samples unless ``|s| > strong_above``;
   * an active weak level escalates to strong when ``|s| > strong_above``
     or when it does not restore the sliding condition: after at least
     ``judge_samples`` samples in it, ``|s|`` has not fallen by
     ``approach_rate * judge_samples * Ts`` over the last ``judge_samples``
     samples. A strong level stays until the layer or a sign change.
   * **DPC pump spin-up**: a strong level (a pump started) is kept for at
     least ``min_charge_samples`` samples unless ``s`` changes sign beyond
     the layer: a motor that is switched off before it has spun up has cost
     energy and moved no air.

5. level -> mode (chamber choice of :mod:`pneumpc.control.baseline`):
   weak = exhaust the opposing chamber (M5 towards +y, M4 towards -y) when
   it is above ``P_atm + exhaust_margin_Pa``, else the strong mode; strong
   = charge the driving chamber (M2 towards +y, M3 towards -y; in VC only
   while the tank is above it, else the weak mode if available, else M1).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, fields
from typing import Any, Mapping

from pneumpc.control.baseline import (
    M1,
    BaselineController,
    check_int,
    check_number,
)
from pneumpc.errors import PneumpcConfigError
from pneumpc.signals import Measurement

__all__ = ["SMCConfig", "SlidingModeController"]


@dataclass(frozen=True)
class SMCConfig:
    """Settings of :class:`SlidingModeController` (SPEC 14).

    Attributes
    ----------
    lam : float
        Slope of the sliding surface ``s = edot + lam e + lam_i I`` [1/s], > 0.
    lam_i : float
        Integral weight [1/s^2], >= 0 (0: no integral term).
    tau_a : float
        Weight of the error acceleration ``eddot = rddot - a`` in the sliding
        variable [s], >= 0 (0: the first-order surface). The mode sets the
        chamber pressures' rate, so it acts on the jerk; ``tau_a > 0`` makes
        the surface of relative degree one in the force, as the plant's
        third order needs (``a`` by backward difference of the velocity).
    integral_limit : float
        Largest ``|lam_i I|`` (anti-windup clamp) [m/s], >= 0.
    boundary_in : float
        An active mode returns to hold (M1) when ``|s|`` falls below this [m/s], >= 0.
    boundary_out : float
        Hold is left when ``|s|`` rises above this [m/s], >= ``boundary_in``.
    strong_above : float
        ``|s|`` above which the strong (charging) mode is used at once [m/s],
        >= ``boundary_out``.
    judge_samples : int
        Samples a weak mode is given before it is judged [samples], >= 1.
    approach_rate : float
        Least rate at which ``|s|`` must fall under a weak mode for it to
        count as restoring the sliding condition [m/s^2], >= 0.
    exhaust_margin_Pa : float
        A chamber is exhausted (weak mode) only while above ``P_atm`` by
        this much [Pa], >= 0.
    min_charge_samples : int
        DPC: least samples a started pump is kept on (unless ``s`` changes
        sign beyond the layer) [samples], >= 0. Not used in VC.
    rest_samples : int
        Hysteresis in time: once an active mode has returned to hold, hold
        is kept at least this long unless ``|s| > strong_above``
        [samples], >= 0. A pulse moves the air spring of the closed
        chambers, which rings at its natural frequency (~9 Hz, docs/baselines.md);
        deciding again before that has shown up in the position chases it.
    lookahead : int or None
        Reference ``yd(t_k + lookahead Ts)`` [samples], >= 0; None takes
        the actuation delay ``d = d_sw + d_hw`` of the parameters.
    """

    lam: float = 10.0
    lam_i: float = 0.0
    tau_a: float = 0.0
    integral_limit: float = 0.02
    boundary_in: float = 0.005
    boundary_out: float = 0.01
    strong_above: float = 0.1
    judge_samples: int = 3
    approach_rate: float = 0.0
    exhaust_margin_Pa: float = 20e3
    min_charge_samples: int = 0
    rest_samples: int = 0
    lookahead: int | None = None

    def __post_init__(self) -> None:
        o = "controller"
        object.__setattr__(self, "lam", check_number(o, "lam", self.lam, unit="1/s", strict=True))
        for name, unit in (("lam_i", "1/s^2"), ("tau_a", "s"), ("integral_limit", "m/s"), ("boundary_in", "m/s"),
                           ("boundary_out", "m/s"), ("strong_above", "m/s"),
                           ("approach_rate", "m/s^2"), ("exhaust_margin_Pa", "Pa")):
            object.__setattr__(self, name, check_number(o, name, getattr(self, name), unit=unit))
        object.__setattr__(self, "judge_samples", check_int(o, "judge_samples", self.judge_samples, minimum=1))
        object.__setattr__(self, "min_charge_samples",
                           check_int(o, "min_charge_samples", self.min_charge_samples, minimum=0))
        object.__setattr__(self, "rest_samples", check_int(o, "rest_samples", self.rest_samples, minimum=0))
        object.__setattr__(self, "lookahead", check_int(o, "lookahead", self.lookahead, minimum=0, optional=True))
        if self.boundary_in > self.boundary_out:
            raise PneumpcConfigError(
                f"controller.boundary_in = {self.boundary_in:g} m/s is above controller.boundary_out = "
                f"{self.boundary_out:g} m/s: the hysteresis needs boundary_in <= boundary_out")
        if self.strong_above < self.boundary_out:
            raise PneumpcConfigError(
                f"controller.strong_above = {self.strong_above:g} m/s is below controller.boundary_out = "
                f"{self.boundary_out:g} m/s: the strong mode starts outside the boundary layer, so "
                f"strong_above >= boundary_out")

    def check_timing(self, Ts: float) -> None:
        """Nothing depends on the sample period beyond what ``__post_init__`` checks."""

    def replace(self, **changes: Any) -> "SMCConfig":
        """A copy with ``changes`` applied (validated again)."""
        _known(changes)
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "SMCConfig":
        """Build from a mapping; unknown keys are errors."""
        _known(data)
        return cls(**dict(data))

    def to_dict(self) -> dict[str, Any]:
        """Plain ``dict`` of every field."""
        return dataclasses.asdict(self)


def _known(data: Mapping[str, Any]) -> None:
    unknown = sorted(set(data) - {f.name for f in fields(SMCConfig)})
    if unknown:
        raise PneumpcConfigError(
            f"unknown SMC config key(s) {', '.join(map(repr, unknown))}; allowed keys are: "
            f"{', '.join(f.name for f in fields(SMCConfig))}")


def _sign(x: float) -> int:
    return 1 if x > 0 else (-1 if x < 0 else 0)


class SlidingModeController(BaselineController):
    """Sliding-mode control choosing among the five discrete modes (module docstring).

    Parameters
    ----------
    config : SMCConfig
    params : SystemParams, optional
    circuit : {"DPC", "VC"}
    """

    kind = "smc"
    _config_cls = SMCConfig

    def _reset_law(self) -> None:
        self._level = 0
        self._age = 10**9                   # samples since the level last changed (at rest: long ago)
        self._integral = 0.0                # I = sum e Ts [m s]
        self._abs_s: deque[float] = deque(maxlen=self.config.judge_samples + 1)

    def _on_fallback(self) -> None:
        # M1 was commanded: the law restarts from hold (its judge history is void)
        self._set_level(0)

    def _set_level(self, level: int) -> None:
        if level != self._level:
            self._level = level
            self._age = 0
            self._abs_s.clear()

    def sliding_variable(self, e: float, edot: float, eddot: float = 0.0) -> float:
        """``s = tau_a eddot + edot + lam e + lam_i I`` [m/s] after integrating ``e`` [m] over
        one sample (``edot`` [m/s], ``eddot`` [m/s^2]); updates the clamped integral."""
        c = self.config
        if c.lam_i > 0.0:
            lim = c.integral_limit / c.lam_i
            self._integral = min(max(self._integral + e * self.Ts, -lim), lim)
        return c.tau_a * eddot + edot + c.lam * e + c.lam_i * self._integral

    def next_level(self, s: float) -> int:
        """The signed strength level (-2..2) for sliding variable ``s`` [m/s], given the
        current level and its history (rules 4 of the module docstring)."""
        c = self.config
        a, sig, lvl = abs(s), _sign(s), self._level
        start = sig * (2 if a > c.strong_above else 1)
        if lvl == 0:
            resting = self._age + 1 < c.rest_samples and a <= c.strong_above
            return start if a > c.boundary_out and not resting else 0
        charging_dpc = self.circuit == "DPC" and abs(lvl) == 2
        pinned = charging_dpc and self._age + 1 < c.min_charge_samples
        if sig != _sign(lvl):
            if a > c.boundary_out:
                return start                    # crossed the surface and beyond the layer
            return lvl if pinned else 0
        if a < c.boundary_in:
            return lvl if pinned else 0         # inside the layer: hold
        if abs(lvl) == 1:
            if a > c.strong_above:
                return 2 * sig
            n = c.judge_samples
            if len(self._abs_s) >= n:  # held n samples (the history restarts on a change)
                # |s| n samples ago against now: the weak mode must make |s| fall
                if a >= self._abs_s[-n] - c.approach_rate * n * self.Ts:  # (a stuck carriage: equal)
                    return 2 * sig
        return lvl

    def candidates(self, meas: Measurement, y: float, direction: int) -> list[tuple[float, int]]:
        """The modes that push towards ``direction`` (+1 / -1) now, as ``(force rate [N/s],
        mode)`` sorted weakest first (rule 5): the exhaust of the opposing chamber if it is
        above ``P_atm + exhaust_margin_Pa``, the charge of the driving chamber if it can
        charge; a mode with no estimated flow is left out."""
        out = []
        for m in (self._exhaust_mode(meas, direction, self.config.exhaust_margin_Pa),
                  self._charge_mode(meas, direction)):
            if m:
                rate = self.force_rate(meas, y, m)
                if rate > 0.0:
                    out.append((rate, m))
        return sorted(out)

    def mode_for(self, meas: Measurement, y: float, level: int) -> int:
        """The mode (1..5) for a signed strength ``level`` at position ``y`` [m]: M1 for 0,
        the weakest candidate for +-1, the strongest for +-2, M1 if there is none."""
        if level == 0:
            return M1
        c = self.candidates(meas, y, 1 if level > 0 else -1)
        if not c:
            return M1
        return c[0][1] if abs(level) == 1 else c[-1][1]

    def _law(self, meas: Measurement, y: float, v: float, r: float, rdot: float, a: float,
             rddot: float) -> tuple[int, float, int]:
        s = self.sliding_variable(r - y, rdot - v, rddot - a)
        new = self.next_level(s)
        if new == self._level:
            self._age += 1
        else:
            self._set_level(new)
        self._abs_s.append(abs(s))
        if not math.isfinite(s):  # unreachable with checked inputs; never command on NaN
            self._set_level(0)
            return M1, s, 0
        return self.mode_for(meas, y, self._level), s, self._level
