"""PID with PWM valve switching, for DPC and VC (SPEC 14).

Control law (docs/baselines.md), every sample t_k:

1. reference ``r = yd(t_k + lookahead Ts)``, error ``e = r - y`` [m], error
   rate ``edot = rdot - v`` [m/s] (as the SMC, :mod:`pneumpc.control.baseline`);
2. **dead band**: if ``|e| <= deadband_m`` the duty is 0 and the integral
   is frozen;
3. otherwise the PID duty ``u = Kp e + Ki I + Kd edot`` saturated to
   [-1, 1], with **anti-windup** by conditional integration: ``I += e Ts``
   is kept only if the new unsaturated duty stays within [-1, 1] or the
   step moves the duty back towards it, and ``|Ki I| <= integral_limit``
   always;
4. **PWM**: a carrier of ``N = pwm_period_s / Ts`` samples (a whole
   number, else a configuration error). At the first sample of each period
   the duty is latched as ``n_on = floor(|u| N + 1/2)`` on-samples (0 if fewer
   than ``min_on_samples``) and the direction ``sign(u)``; the active mode
   is commanded for the first ``n_on`` samples of the period, M1 for the
   rest;
5. **chamber choice**, latched with the duty: towards +y exhaust B (M5)
   while ``pb > exhaust_above_Pa``, else charge A (M2); towards -y exhaust
   A (M4) while ``pa > exhaust_above_Pa``, else charge B (M3) (in VC a
   charge only while the tank is above the chamber); the other way is taken
   when the preferred one can hardly push (its estimated force rate,
   :meth:`~pneumpc.control.baseline.BaselineController.force_rate`, below
   :data:`WEAK_FRACTION` of the other's), M1 if neither can. So a chamber
   is let down to ``exhaust_above_Pa`` before the other is charged: the
   chambers keep a preload (stiffness) and cheap exhaust pulses do the
   fine work. In DPC every charge pulse starts a pump that needs ~0.3 s to
   spin up (SPEC 2.6), so the PWM period there must be long enough for a
   pulse to move air: that is what the tuning study chooses.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any, Mapping

from pneumpc.control.baseline import M1, M2, M3, M4, M5, BaselineController, check_int, check_number
from pneumpc.errors import PneumpcConfigError
from pneumpc.signals import Measurement

__all__ = ["PIDConfig", "PIDPWMController", "WEAK_FRACTION"]

#: the preferred chamber is passed over when its force rate is below this fraction of
#: the other way's (it can hardly push: near its supply, near atmosphere, near stall)
WEAK_FRACTION = 0.1


@dataclass(frozen=True)
class PIDConfig:
    """Settings of :class:`PIDPWMController` (SPEC 14).

    Attributes
    ----------
    Kp : float
        Proportional gain, duty per metre of error [1/m], >= 0.
    Ki : float
        Integral gain [1/(m s)], >= 0.
    Kd : float
        Derivative gain, duty per m/s of error rate [s/m], >= 0.
    deadband_m : float
        No duty (and no integration) while ``|e| <=`` this [m], >= 0.
    integral_limit : float
        Largest ``|Ki I|`` (anti-windup clamp) [-], in [0, 1].
    pwm_period_s : float
        PWM carrier period [s], > 0; must be a whole number of samples
        ``Ts`` (checked when the controller is built for a rig).
    min_on_samples : int
        Pulses shorter than this are dropped (duty dead zone) [samples], >= 1.
    exhaust_above_Pa : float
        Exhaust the opposing chamber while above this pressure, else charge
        the driving one [Pa absolute], >= 0.
    lookahead : int or None
        Reference ``yd(t_k + lookahead Ts)`` [samples], >= 0; None takes
        the actuation delay ``d = d_sw + d_hw``.
    """

    Kp: float = 60.0
    Ki: float = 0.0
    Kd: float = 3.0
    deadband_m: float = 0.5e-3
    integral_limit: float = 0.3
    pwm_period_s: float = 0.05
    min_on_samples: int = 1
    exhaust_above_Pa: float = 200e3
    lookahead: int | None = None

    def __post_init__(self) -> None:
        o = "controller"
        for name, unit in (("Kp", "1/m"), ("Ki", "1/(m s)"), ("Kd", "s/m"), ("deadband_m", "m"),
                           ("integral_limit", "-"), ("exhaust_above_Pa", "Pa")):
            object.__setattr__(self, name, check_number(o, name, getattr(self, name), unit=unit))
        if self.integral_limit > 1.0:
            raise PneumpcConfigError(
                f"controller.integral_limit = {self.integral_limit:g} is not allowed: the duty is "
                f"limited to [-1, 1], so the integral's share must lie in [0, 1]")
        object.__setattr__(self, "pwm_period_s",
                           check_number(o, "pwm_period_s", self.pwm_period_s, unit="s", strict=True))
        object.__setattr__(self, "min_on_samples", check_int(o, "min_on_samples", self.min_on_samples, minimum=1))
        object.__setattr__(self, "lookahead", check_int(o, "lookahead", self.lookahead, minimum=0, optional=True))

    def pwm_samples(self, Ts: float) -> int:
        """PWM period in samples of ``Ts`` [s]; raises if it is not a whole number of them."""
        n = round(self.pwm_period_s / Ts)
        if n < 1 or abs(n * Ts - self.pwm_period_s) > 1e-9 * max(Ts, self.pwm_period_s):
            lo, hi = max(1, math.floor(self.pwm_period_s / Ts)), max(1, math.ceil(self.pwm_period_s / Ts))
            raise PneumpcConfigError(
                f"controller.pwm_period_s = {self.pwm_period_s!r} s is not a whole number of samples "
                f"Ts = {Ts:g} s; the PWM carrier switches at samples only, so use a multiple of Ts, "
                f"e.g. {lo * Ts:g} or {hi * Ts:g}")
        if self.min_on_samples > n:
            raise PneumpcConfigError(
                f"controller.min_on_samples = {self.min_on_samples} is longer than the PWM period of "
                f"{n} samples (pwm_period_s = {self.pwm_period_s:g} s): every pulse would be dropped")
        return int(n)

    def check_timing(self, Ts: float) -> None:
        """Raise :class:`PneumpcConfigError` if the PWM period does not fit ``Ts`` [s]."""
        self.pwm_samples(Ts)

    def replace(self, **changes: Any) -> "PIDConfig":
        """A copy with ``changes`` applied (validated again)."""
        _known(changes)
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "PIDConfig":
        """Build from a mapping; unknown keys are errors."""
        _known(data)
        return cls(**dict(data))

    def to_dict(self) -> dict[str, Any]:
        """Plain ``dict`` of every field."""
        return dataclasses.asdict(self)


def _known(data: Mapping[str, Any]) -> None:
    unknown = sorted(set(data) - {f.name for f in fields(PIDConfig)})
    if unknown:
        raise PneumpcConfigError(
            f"unknown PID config key(s) {', '.join(map(repr, unknown))}; allowed keys are: "
            f"{', '.join(f.name for f in fields(PIDConfig))}")


class PIDPWMController(BaselineController):
    """PID on the position error, its duty turned into modes by PWM (module docstring).

    Parameters
    ----------
    config : PIDConfig
    params : SystemParams, optional
    circuit : {"DPC", "VC"}
    """

    kind = "pid"
    _config_cls = PIDConfig

    def _reset_law(self) -> None:
        self.N = self.config.pwm_samples(self.Ts)   # PWM period [samples]
        self._phase = 0          # sample within the PWM period, 0..N-1
        self._integral = 0.0     # I = sum e Ts [m s]
        self._n_on = 0           # latched on-samples of this period
        self._mode_on = M1       # latched active mode of this period

    def _on_fallback(self) -> None:
        # a rejected sample cancels the rest of the current pulse; the carrier runs on
        self._n_on = 0
        self._phase = (self._phase + 1) % self.N

    def duty(self, e: float, edot: float) -> float:
        """Saturated duty ``u`` in [-1, 1] for error ``e`` [m] and error rate ``edot`` [m/s],
        with the dead band and the conditional integration (rules 2-3); updates ``I``."""
        c = self.config
        if abs(e) <= c.deadband_m:
            return 0.0
        pd = c.Kp * e + c.Kd * edot
        if c.Ki > 0.0:
            lim = c.integral_limit / c.Ki
            trial = min(max(self._integral + e * self.Ts, -lim), lim)
            u_new = pd + c.Ki * trial
            u_old = pd + c.Ki * self._integral
            if abs(u_new) <= 1.0 or abs(u_new) < abs(u_old):
                self._integral = trial
        u = pd + c.Ki * self._integral
        return min(max(u, -1.0), 1.0)

    def pulse_samples(self, u: float) -> int:
        """On-samples of a PWM period for duty ``u`` (rule 4): ``floor(|u| N + 1/2)``, 0 below
        ``min_on_samples``."""
        n = int(math.floor(abs(u) * self.N + 0.5))  # half rounds up (not Python's half-to-even)
        return n if n >= self.config.min_on_samples else 0

    def mode_for(self, meas: Measurement, y: float, u: float) -> int:
        """The active mode for a duty of sign ``sign(u)`` at position ``y`` [m] (rule 5);
        M1 for ``u = 0`` or when neither way can push."""
        if u == 0.0:
            return M1
        d = 1 if u > 0 else -1
        exhaust, charge = (M5, M2) if d > 0 else (M4, M3)
        p_opp = meas.pb if d > 0 else meas.pa
        first, other = (exhaust, charge) if p_opp > self.config.exhaust_above_Pa else (charge, exhaust)
        if other == charge and not self._charge_mode(meas, d):
            other = 0
        if first == charge and not self._charge_mode(meas, d):
            first = 0
        r_first = self.force_rate(meas, y, first) if first else 0.0
        r_other = self.force_rate(meas, y, other) if other else 0.0
        # the preferred way, unless it can hardly push (a chamber near its supply or
        # near atmosphere, a pump near stall): then the other way
        if r_first > 0.0 and r_first >= WEAK_FRACTION * r_other:
            return first
        return other if r_other > 0.0 else M1

    def _law(self, meas: Measurement, y: float, v: float, r: float, rdot: float, a: float,
             rddot: float) -> tuple[int, float, int]:
        u = self.duty(r - y, rdot - v)
        if self._phase == 0:
            self._n_on = self.pulse_samples(u)
            self._mode_on = self.mode_for(meas, y, u) if self._n_on else M1
        mode = self._mode_on if self._phase < self._n_on else M1
        level = self._n_on if self._mode_on in (M2, M5) else -self._n_on
        self._phase = (self._phase + 1) % self.N
        return mode, u, level
