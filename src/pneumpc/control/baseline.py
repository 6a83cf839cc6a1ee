"""Common machinery of the baseline controllers SMC and PID-PWM (SPEC 14).

The baselines satisfy the same controller protocol as DVMPC3P/DVMPC3V, the
one the closed loop uses (``reset()``, ``step(meas, window, pump_on=...)``,
``window_length``, ``last_solve``, ``observe(meas, mode, pump_on)``,
``circuit``, ``Ts``, ``config.to_dict()``): a mode 1..5 per sample from the
measurement and the setpoint window. What they share lives here:

* the **fallback**: a measurement that fails the plausibility check every
  controller shares (:func:`pneumpc.signals.check_measurement`, the one
  DVMPC uses) or a non-finite setpoint window gives M1 with the reason in
  ``last_solve.fallback`` (SPEC 9: safe fallback on bad sensor values);
* the **reference**: the setpoint ``lookahead`` samples ahead (default the
  actuation delay ``d = d_sw + d_hw``, SPEC 3: a mode commanded now acts
  ``d`` samples later; DVMPC sees the future setpoint too, SPEC 5.1) and
  its rate by forward difference;
* the **velocity**: backward difference of the measured position over the
  time since the last valid sample (as DVMPC, SPEC 5.2);
* the **chamber choice** for a wanted direction of force (SPEC 1.1):
  towards +y either exhaust B (M5) or charge A (M2), towards -y either
  exhaust A (M4) or charge B (M3). Exhausting the opposing chamber uses
  one valve and no pump, so it is the cheap ("weak") way; it is only
  available while that chamber is above atmosphere by a margin. Charging
  the driving chamber is the strong way; in VC it is only useful while the
  tank is above the chamber (else the air would flow back into the tank).

The VC tank supervisor is not the controller's business: the closed loop
runs it unchanged, and ``pump_on`` is ignored here.
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass
from typing import Any, ClassVar, Sequence

import numpy as np

from pneumpc.control.estimator import VelocityEstimator
from pneumpc.errors import PneumpcConfigError, PneumpcInputError
from pneumpc.models import pump_mass_flow, valve_mass_flow
from pneumpc.params import DEFAULT_PARAMS, SystemParams, reading_params
from pneumpc.readings import DEFAULT_VARIANT
from pneumpc.signals import Y_MARGIN_M, Measurement, check_measurement

__all__ = ["BaselineInfo", "BaselineController", "M1", "M2", "M3", "M4", "M5"]

#: the five modes of SPEC 1.1, by number
M1, M2, M3, M4, M5 = 1, 2, 3, 4, 5
#: largest setpoint rate [m/s] and acceleration [m/s^2] taken from the window's differences
RATE_LIMIT = 1.0
ACCEL_LIMIT = 10.0


def _clip(x: float, lim: float) -> float:
    return min(max(x, -lim), lim)


@dataclass(frozen=True)
class BaselineInfo:
    """What happened at the last :meth:`BaselineController.step`.

    Attributes
    ----------
    mode : int
        Mode commanded (1..5).
    solve_ms : float
        Wall time of the control law [ms] (0 on fallback).
    step_ms : float
        Wall time of the whole step [ms].
    fallback : str
        Why M1 was commanded regardless of the law; "" if not.
    solver : str
        ``"smc"`` or ``"pid"`` (shown in the report's solve-time table).
    reference_m : float
        Reference position used, ``yd(t_k + lookahead Ts)`` [m].
    error_m : float
        Position error ``e = reference - y`` [m].
    signal : float
        SMC: the sliding variable ``s`` [m/s]; PID: the saturated duty
        ``u`` in [-1, 1] [-]. NaN on fallback.
    level : int
        SMC: the signed mode strength (-2..2, 0 = hold); PID: the signed
        number of on-samples of the current PWM period.
    """

    mode: int = 1
    solve_ms: float = 0.0
    step_ms: float = 0.0
    fallback: str = ""
    solver: str = ""
    reference_m: float = math.nan
    error_m: float = math.nan
    signal: float = math.nan
    level: int = 0


def is_int(v: Any) -> bool:
    """An integer (Python or NumPy), not a bool."""
    return isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_))


def check_number(owner: str, name: str, v: Any, *, unit: str, minimum: float = 0.0,
                 strict: bool = False, allow_inf: bool = False) -> float:
    """``float(v)`` if it is a real number ``>= minimum`` (``>`` if ``strict``), else a
    :class:`PneumpcConfigError` naming the field, its unit and what is allowed."""
    ok = (isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))
          and not math.isnan(v) and (allow_inf or math.isfinite(v))
          and (v > minimum if strict else v >= minimum))
    if not ok:
        rel = ">" if strict else ">="
        raise PneumpcConfigError(
            f"{owner}.{name} = {v!r} is not allowed: it must be a finite number {rel} {minimum:g} "
            f"[{unit}]" + (" (a negative or NaN gain would make the controller push away from "
                           "the setpoint or decide nothing)" if minimum == 0.0 else ""))
    return float(v)


def check_int(owner: str, name: str, v: Any, *, minimum: int, unit: str = "samples",
              optional: bool = False) -> int | None:
    """``int(v)`` if it is an integer ``>= minimum`` (or None when ``optional``)."""
    if v is None and optional:
        return None
    if not is_int(v) or v < minimum:
        extra = " or None (the actuation delay d)" if optional else ""
        raise PneumpcConfigError(
            f"{owner}.{name} = {v!r} is not allowed: it must be an integer >= {minimum} [{unit}]{extra}")
    return int(v)


class BaselineController:
    """Base class of :class:`~pneumpc.control.smc.SlidingModeController` and
    :class:`~pneumpc.control.pid.PIDPWMController` (use those).

    Parameters
    ----------
    config : SMCConfig or PIDConfig
        The controller's settings (validated, frozen).
    params : SystemParams, optional
        Rig parameters: ``timing`` (Ts, delay), ``geometry`` (travel limits
        of the plausibility check), ``gas.P_atm`` [Pa]; if omitted, the
        reading ``variant``'s (:func:`pneumpc.params.reading_params`).
    variant : {"rig", "rig-0.2", "literal"}
        Reading of the source for omitted ``params`` (SPEC 17.3; default ``"rig"``).
    circuit : {"DPC", "VC"}
        The circuit controlled.
    """

    kind: ClassVar[str]
    _config_cls: ClassVar[type]

    def __init__(self, config: Any, params: SystemParams | None = None, circuit: str = "DPC", *,
                 variant: str = DEFAULT_VARIANT) -> None:
        if params is None:  # the default reading's rig, as the command line (SPEC 17.3, D-WF6)
            params = reading_params(variant)
        if not isinstance(config, self._config_cls):
            raise PneumpcConfigError(
                f"config must be a {self._config_cls.__name__}, got {type(config).__name__}")
        if not isinstance(params, SystemParams):
            raise PneumpcConfigError(
                f"params must be a pneumpc.params.SystemParams (e.g. DEFAULT_PARAMS), got "
                f"{type(params).__name__}")
        c = str(circuit).upper()
        if c not in ("DPC", "VC"):
            raise PneumpcConfigError(f"circuit = {circuit!r} must be 'DPC' or 'VC'")
        config.check_timing(params.timing.Ts)
        self.config = config
        self.params = params
        self.circuit = c
        self.Ts = float(params.timing.Ts)
        self.d = int(params.timing.delay)
        self.lookahead = self.d if config.lookahead is None else int(config.lookahead)
        self._p_atm = float(params.gas.P_atm)
        g = params.geometry
        # the velocity estimator shared with DVMPC (control/estimator.py; raw difference at stops)
        self.estimator = VelocityEstimator(self.Ts, g.y_min, g.y_max, zero_into_stops=False,
                                           y_margin=Y_MARGIN_M)
        self.reset()

    # ----------------------------------------------------------------- API
    @property
    def window_length(self) -> int:
        """Setpoints needed per step: ``yd(t_k + j Ts)`` for ``j = 0..lookahead+1``."""
        return self.lookahead + 2

    def reset(self) -> None:
        """Forget the past: at rest, no previous position, the law's memory cleared."""
        self.estimator.reset()
        self._v_prev = math.nan
        self._reset_law()
        self.last_solve = BaselineInfo(solver=self.kind)

    def step(self, meas: Measurement, setpoint_window: Sequence[float] | np.ndarray,
             pump_on: bool = False) -> int:
        """Choose the mode (1..5) to command at ``meas.t``.

        Parameters
        ----------
        meas : Measurement
            Sensors at t_k.
        setpoint_window : array_like, length :attr:`window_length`
            ``yd(t_k + j Ts)`` for ``j = 0..lookahead+1`` [m].
        pump_on : bool
            VC pump switch of the supervisor (not used by the law).

        Returns
        -------
        int
            Mode 1..5; M1 with the reason in ``last_solve.fallback`` on a bad
            measurement or a non-finite window (no exception).

        Raises
        ------
        PneumpcInputError
            If ``setpoint_window`` is not :attr:`window_length` numbers.
        """
        t0 = time.perf_counter()
        win = self._window(setpoint_window)
        reason = self._check(meas)
        if not reason and not np.all(np.isfinite(win)):
            reason = "setpoint window has non-finite values"
        if reason:
            self._fallback_memory(meas)
            self._on_fallback()
            self.last_solve = BaselineInfo(mode=M1, step_ms=(time.perf_counter() - t0) * 1e3,
                                           fallback=reason, solver=self.kind)
            return M1
        y = self._clamp_y(float(meas.y))
        est = self.estimator
        v = est.velocity(y)
        a = 0.0 if math.isnan(self._v_prev) else (v - self._v_prev) / (est.gap * self.Ts)
        L_ = self.lookahead
        r = float(win[L_])
        # setpoint rate and acceleration by differences, clipped so a step is not read as a
        # huge rate (the cycloid of SPEC 6.1 stays far inside: 0.28 m/s, 1.76 m/s^2)
        rdot = _clip((float(win[L_ + 1]) - r) / self.Ts, RATE_LIMIT)
        rddot = 0.0 if L_ == 0 else _clip(
            (float(win[L_ + 1]) - 2.0 * r + float(win[L_ - 1])) / self.Ts ** 2, ACCEL_LIMIT)
        ts = time.perf_counter()
        mode, signal, level = self._law(meas, y, v, r, rdot, a, rddot)
        solve_ms = (time.perf_counter() - ts) * 1e3
        est.accept(y)
        self._v_prev = v
        self.last_solve = BaselineInfo(
            mode=int(mode), solve_ms=solve_ms, step_ms=(time.perf_counter() - t0) * 1e3,
            solver=self.kind, reference_m=r, error_m=r - y, signal=float(signal), level=int(level))
        return int(mode)

    def observe(self, meas: Measurement, mode: int, pump_on: bool = False) -> None:
        """Record a sample commanded by someone else (the VC pre-charge: M1, pump on).

        Only the position memory (for the velocity) is updated; the law's
        state is that of a controller that held M1.
        """
        if not (is_int(mode) and 1 <= int(mode) <= 5):
            raise PneumpcInputError(f"mode = {mode!r} must be an integer 1..5")
        if self._check(meas):
            self._fallback_memory(meas)
        else:
            y = self._clamp_y(float(meas.y))
            v = self.estimator.velocity(y)
            self.estimator.accept(y)
            self._v_prev = v

    def overruled(self, mode: int, pump_on: bool = False) -> None:
        """The mode :meth:`step` last returned was not applied; ``mode`` (1..5) was (the rig
        loop's safe state after an overrun, SPEC 13). The law's record of the modes it
        commanded, if it keeps one (the MPC's delay compensation), then holds ``mode``."""
        if not (is_int(mode) and 1 <= int(mode) <= 5):
            raise PneumpcInputError(f"mode = {mode!r} must be an integer 1..5")
        self._on_overruled(int(mode))

    # ------------------------------------------------------------ internals
    def _reset_law(self) -> None:
        raise NotImplementedError

    def _on_overruled(self, mode: int) -> None:
        """The law's reaction to its last mode being replaced by ``mode`` (default: nothing;
        SMC and PID-PWM keep no record of the modes they commanded)."""

    def _on_fallback(self) -> None:
        """The law's reaction to a rejected sample (default: nothing)."""

    def _law(self, meas: Measurement, y: float, v: float, r: float, rdot: float, a: float,
             rddot: float) -> tuple[int, float, int]:
        """``(mode, signal, level)`` from position ``y`` [m], velocity ``v`` [m/s], acceleration
        ``a`` [m/s^2] and the reference ``r`` [m], its rate ``rdot`` [m/s] and acceleration
        ``rddot`` [m/s^2]."""
        raise NotImplementedError

    def _check(self, meas: Any) -> str:
        """Why ``meas`` is implausible, or "" (the check shared with DVMPC and the rig loop)."""
        g = self.params.geometry
        return check_measurement(meas, y_min=g.y_min, y_max=g.y_max, has_tank=self.circuit == "VC")

    def _fallback_memory(self, meas: Any) -> None:
        self._v_prev = math.nan   # no acceleration across a rejected sample
        # as DVMPC (D-C8): a finite, nearly plausible position still serves the next velocity
        self.estimator.reject(getattr(meas, "y", math.nan))

    def _clamp_y(self, y: float) -> float:
        g = self.params.geometry
        return min(max(y, g.y_min), g.y_max)

    def _window(self, setpoint_window: object) -> np.ndarray:
        try:
            win = np.asarray(setpoint_window, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise PneumpcInputError(
                f"setpoint_window must be {self.window_length} numbers yd(t_k + j Ts) [m]; "
                f"could not read it as numbers ({exc})") from None
        if win.size != self.window_length:
            raise PneumpcInputError(
                f"setpoint_window has {win.size} values; {type(self).__name__} needs exactly "
                f"{self.window_length} (yd at t_k + j Ts, j = 0..lookahead+1)")
        return win

    # chamber choice (SPEC 1.1), shared by both laws
    def _exhaust_mode(self, meas: Measurement, direction: int, margin_Pa: float) -> int:
        """The exhaust mode that pushes towards ``direction`` (+1: M5, -1: M4), or 0 if the
        chamber to be exhausted is not above ``P_atm + margin_Pa``."""
        p = meas.pb if direction > 0 else meas.pa
        if p > self._p_atm + margin_Pa:
            return M5 if direction > 0 else M4
        return 0

    def _charge_mode(self, meas: Measurement, direction: int) -> int:
        """The charge mode that pushes towards ``direction`` (+1: M2, -1: M3), or 0 in VC when
        the tank is not above that chamber (charging would blow air back into the tank)."""
        if self.circuit == "VC":
            p = meas.pa if direction > 0 else meas.pb
            if not meas.pt > p:
                return 0
        return M2 if direction > 0 else M3

    def force_rate(self, meas: Measurement, y: float, mode: int) -> float:
        """Estimated rate of change of the pneumatic force under ``mode`` [N/s], at rest.

        ``|dF_p/dt| = A K R T mdot / V(y)`` for the one chamber the mode
        changes (SPEC 2.2 without the piston-motion term), with ``mdot`` by
        SPEC 2.4 through the mode's valve (an exhaust to atmosphere, a VC
        charge from the tank), or by SPEC 2.6 for a DPC pump at its running
        speed (what the pump delivers once spun up). 0 for M1 or no flow.
        """
        p, g, gas = self.params, self.params.geometry, self.params.gas
        krt = gas.K * gas.R * gas.T
        v_a = g.A_a * y + g.V_a0                       # SPEC 2.1 chamber volumes
        v_b = g.A_b * (g.L - y) + g.V_b0
        if mode == M2:
            if self.circuit == "DPC":  # no flow at or above the stall pressure (SPEC 2.6, as the plant)
                mdot = (pump_mass_flow(p.pumps.A.speed_setpoint_rpm, meas.pa, p.pumps.A)
                        if meas.pa < p.pumps.A.stall_pressure else 0.0)
            else:
                mdot = valve_mass_flow(meas.pt, meas.pa, p.valves.CV1, gas=gas)
            return max(float(mdot), 0.0) * krt * g.A_a / v_a
        if mode == M3:
            if self.circuit == "DPC":
                mdot = (pump_mass_flow(p.pumps.B.speed_setpoint_rpm, meas.pb, p.pumps.B)
                        if meas.pb < p.pumps.B.stall_pressure else 0.0)
            else:
                mdot = valve_mass_flow(meas.pt, meas.pb, p.valves.CV2, gas=gas)
            return max(float(mdot), 0.0) * krt * g.A_b / v_b
        if mode == M4:
            return max(float(valve_mass_flow(meas.pa, self._p_atm, p.valves.EV1, gas=gas)), 0.0) * krt * g.A_a / v_a
        if mode == M5:
            return max(float(valve_mass_flow(meas.pb, self._p_atm, p.valves.EV2, gas=gas)), 0.0) * krt * g.A_b / v_b
        return 0.0
