"""Conventional (continuous-input) linear MPC baseline, for DPC and VC (SPEC 19).

The source's future work asks for DVMPC to be compared with "SMC and
conventional MPC". This is the conventional MPC: a linear model, bounded
continuous inputs, a quadratic cost, one QP per sample (OSQP, sparse,
warm started), and a PWM modulator that turns the continuous input into
the five modes (docs/baselines.md section 6, decisions D-B8 ... D-B12).

Model (SPEC 2.2, 2.4, 2.6, 2.7), state ``x = (y, v, Pa, Pb)`` [m, m/s, Pa, Pa]
and input ``u = (mdot_a, mdot_b)`` [kg/s], the net mass flow into each chamber:

    ydot  = v
    vdot  = (Pa A_a - Pb A_b - P_atm A_rod - F_f(y, v)) / M
    Padot = (K R T mdot_a - K A_a v Pa) / (A_a y + V_a0)
    Pbdot = (K R T mdot_b + K A_b v Pb) / (A_b (L - y) + V_b0)

It is **re-linearised about the measured state every sample** (Jacobians
:func:`jacobians`, exact zero-order-hold discretisation of the affine model
with ``expm``): the actuator's gain changes by a factor of ~25 between the
ends of the stroke (the chamber volumes) and with the pressures, so no single
identified model fits the whole 0-0.12 m travel (D-B8).

The **inputs of the QP are the duties** ``d = (d2, d3, d4, d5)`` in [0, 1] of
the four active modes M2..M5 over a sample, with ``d2 + d3 + d4 + d5 <= 1``:
the modes are mutually exclusive (SPEC 1.1), so the flows a PWM period can
deliver on average are exactly the convex hull this describes. The chamber
flows are ``mdot_a = ubar2 d2 - ubar4 d4`` and ``mdot_b = ubar3 d3 - ubar5 d5``
with the bounds ``ubar`` at the measured pressures (held over the horizon):
DPC charge = the pump's flow at its running speed and the chamber pressure
(0 at stall), VC charge = the charge valve's flow from the tank (0 unless
the tank is above the chamber), exhaust = the exhaust valve's flow to
atmosphere (0 within ``exhaust_margin_Pa`` of it) (D-B9).

Cost over the horizon ``j = 1..N`` (the QP starts ``d`` samples ahead: the
state is first propagated over the actuation delay with the modes already
commanded, SPEC 3)::

    sum_j  w_y (r_j - y_j)^2 + w_v (rdot_j - v_j)^2
         + w_u |d_j|^2 + w_du |d_j - d_{j-1}|^2 + w_e E . d_j

with ``E`` the electrical energy of each mode at full duty for one sample
[J] (an energy proxy: valve coil power, DPC pump power at the chamber
pressure, VC the pump energy per kilogram of air at the tank pressure times
the air drawn).

The **modulator** is the PID-PWM one (:mod:`pneumpc.control.pid`): a carrier
of a whole number of samples, duties latched at the first sample of each
period, ``n_on = floor(d N + 1/2)`` on-samples (0 below ``min_on_samples``),
then M1; as four duties may be non-zero, the modes share the period in order
of decreasing duty (D-B10). In DPC a charge mode runs the pump of the chamber
being charged (M2 = CV1 + pump A, M3 = CV2 + pump B, SPEC 1.1).

A QP that OSQP does not solve (status other than solved / solved
inaccurate) gives **M1** with the status in ``last_solve.fallback`` and
cancels the latched pulse (fail safe, D-B11).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from dataclasses import dataclass, fields
from typing import Any, Mapping, Sequence

import numpy as np
import scipy.sparse as sp

from pneumpc.control.baseline import (
    M1, M2, M3, M4, M5, BaselineController, BaselineInfo, check_int, check_number)
from pneumpc.control.pid import PIDConfig
from pneumpc.errors import PneumpcConfigError
from pneumpc.models import pump_mass_flow, pump_power, valve_mass_flow
from pneumpc.params import DEFAULT_PARAMS, SystemParams
from pneumpc.readings import DEFAULT_VARIANT
from pneumpc.signals import Measurement

__all__ = ["MPCConfig", "MPCController", "MPCInfo", "QPProblem", "LinearModel", "jacobians",
           "continuous_dynamics", "discretise", "input_bounds", "mode_energy", "pwm_schedule",
           "ACTIVE_MODES"]

#: the modes whose duties are the QP's inputs, in input order
ACTIVE_MODES: tuple[int, ...] = (M2, M3, M4, M5)
#: state scaling inside the QP [m, m/s, Pa, Pa] (OSQP converges far better on O(1) numbers)
STATE_SCALE = np.array([0.01, 0.1, 1e5, 1e5])
#: setpoint rate limit used for the velocity reference [m/s] (as the other baselines)
RATE_LIMIT = 1.0


@dataclass(frozen=True)
class MPCConfig:
    """Settings of :class:`MPCController` (SPEC 19).

    Attributes
    ----------
    horizon : int
        Prediction (and control) horizon N [samples], 1..200.
    w_y : float
        Weight of the squared position error [1/m^2], > 0.
    w_v : float
        Weight of the squared velocity error against the setpoint rate [s^2/m^2], >= 0.
    w_u : float
        Weight of the squared duties [-], >= 0.
    w_du : float
        Weight of the squared change of duties from sample to sample [-], >= 0.
    w_e : float
        Weight of the energy proxy [1/J], >= 0 (0: no energy term).
    pwm_period_s : float
        Modulator carrier period [s], a whole number of samples (as PID-PWM).
    min_on_samples : int
        Pulses shorter than this are dropped [samples], >= 1 (as PID-PWM).
    exhaust_margin_Pa : float
        An exhaust can push only while its chamber is above ``P_atm +`` this [Pa], >= 0.
    qp_eps : float
        OSQP absolute and relative tolerance [-], > 0.
    qp_max_iter : int
        OSQP iteration limit [-], >= 10; reaching it is a solver failure (M1).
    lookahead : int or None
        Actuation delay compensated by propagating the state over it before
        the horizon starts [samples], >= 0; None takes ``d = d_sw + d_hw``.
    sensor_lag_compensation : bool
        Invert the pressure sensors' first-order RC filter (corner
        ``timing.pressure_filter_hz``) before linearising, as DVMPC's option of
        the same name does (the 32 ms lag otherwise makes the MPC chase its
        own charge pulses).
    """

    horizon: int = 20
    w_y: float = 1e6
    w_v: float = 0.0
    w_u: float = 100.0
    w_du: float = 1e-1
    w_e: float = 0.0
    pwm_period_s: float = 0.03
    min_on_samples: int = 1
    exhaust_margin_Pa: float = 2e3
    qp_eps: float = 1e-4
    qp_max_iter: int = 4000
    lookahead: int | None = None
    sensor_lag_compensation: bool = True

    def __post_init__(self) -> None:
        o = "controller"
        if not isinstance(self.sensor_lag_compensation, (bool, np.bool_)):
            raise PneumpcConfigError(
                f"controller.sensor_lag_compensation = {self.sensor_lag_compensation!r} must be "
                f"true or false")
        object.__setattr__(self, "sensor_lag_compensation", bool(self.sensor_lag_compensation))
        h = check_int(o, "horizon", self.horizon, minimum=1)
        if h > 200:
            raise PneumpcConfigError(
                f"controller.horizon = {h} is not allowed: it must be an integer in 1..200 [samples] "
                f"(a 2 s prediction at Ts = 10 ms; longer horizons only cost solve time)")
        object.__setattr__(self, "horizon", h)
        object.__setattr__(self, "w_y", check_number(o, "w_y", self.w_y, unit="1/m^2", strict=True))
        for name, unit in (("w_v", "s^2/m^2"), ("w_u", "-"), ("w_du", "-"), ("w_e", "1/J"),
                           ("exhaust_margin_Pa", "Pa")):
            object.__setattr__(self, name, check_number(o, name, getattr(self, name), unit=unit))
        object.__setattr__(self, "pwm_period_s",
                           check_number(o, "pwm_period_s", self.pwm_period_s, unit="s", strict=True))
        object.__setattr__(self, "qp_eps", check_number(o, "qp_eps", self.qp_eps, unit="-", strict=True))
        object.__setattr__(self, "min_on_samples", check_int(o, "min_on_samples", self.min_on_samples, minimum=1))
        object.__setattr__(self, "qp_max_iter", check_int(o, "qp_max_iter", self.qp_max_iter, minimum=10,
                                                          unit="iterations"))
        object.__setattr__(self, "lookahead", check_int(o, "lookahead", self.lookahead, minimum=0, optional=True))

    def pwm_samples(self, Ts: float) -> int:
        """PWM period in samples of ``Ts`` [s] (the PID-PWM rule and its error messages)."""
        return PIDConfig(pwm_period_s=self.pwm_period_s, min_on_samples=self.min_on_samples).pwm_samples(Ts)

    def check_timing(self, Ts: float) -> None:
        """Raise :class:`PneumpcConfigError` if the PWM period does not fit ``Ts`` [s]."""
        self.pwm_samples(Ts)

    def replace(self, **changes: Any) -> "MPCConfig":
        """A copy with ``changes`` applied (validated again)."""
        _known(changes)
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "MPCConfig":
        """Build from a mapping; unknown keys are errors."""
        _known(data)
        return cls(**dict(data))

    def to_dict(self) -> dict[str, Any]:
        """Plain ``dict`` of every field."""
        return dataclasses.asdict(self)


def _known(data: Mapping[str, Any]) -> None:
    unknown = sorted(set(data) - {f.name for f in fields(MPCConfig)})
    if unknown:
        raise PneumpcConfigError(
            f"unknown MPC config key(s) {', '.join(map(repr, unknown))}; allowed keys are: "
            f"{', '.join(f.name for f in fields(MPCConfig))}")


# --------------------------------------------------------------------------
# the model and its linearisation
# --------------------------------------------------------------------------


def _friction(y: float, v: float, fp: float, params: SystemParams) -> tuple[float, float, float]:
    """Friction of the linear model ``(F, dF/dy, dF/dv)`` [N, N/m, N s/m] (SPEC 2.7).

    For ``v != 0`` the dynamic fit of the direction of motion and its exact
    derivatives. At rest (``v == 0``) the value is the static branch of SPEC
    2.7 (it balances the pneumatic force ``fp`` [N] up to ``F_s(y)``), but its
    derivative with respect to the pressures is not used: a linear model
    through it would say the pressures do not move the carriage. The
    derivatives there are those of a viscous friction with the mean slope of
    the two dynamic fits at ``v = 0`` (D-B8).
    """
    fr = params.friction
    if v == 0.0:
        cp, cn = fr.dynamic_pos, fr.dynamic_neg
        slope = 0.5 * ((cp[1] + cp[3] * y) + (cn[1] + cn[3] * y))
        c = fr.static
        fs = c[0] * y * y + c[1] * y + c[2]
        return min(max(fp, -fs), fs), 0.0, slope
    c = fr.dynamic_pos if v > 0.0 else fr.dynamic_neg
    f = c[0] * y + c[1] * v + c[2] * y * y + c[3] * y * v + c[4] * v * v + c[5]
    return f, c[0] + 2.0 * c[2] * y + c[3] * v, c[1] + c[3] * y + 2.0 * c[4] * v


def continuous_dynamics(x: np.ndarray, u: np.ndarray, params: SystemParams = DEFAULT_PARAMS) -> np.ndarray:
    """``dx/dt`` of the MPC's nonlinear model (module docstring) [m/s, m/s^2, Pa/s, Pa/s].

    Parameters
    ----------
    x : array_like, (4,)
        ``(y [m], v [m/s], Pa [Pa], Pb [Pa])``.
    u : array_like, (2,)
        Net mass flows into A and B [kg/s].
    params : SystemParams
    """
    g, gas = params.geometry, params.gas
    y, v, pa, pb = (float(s) for s in x)
    ma, mb = (float(s) for s in u)
    krt = gas.K * gas.R * gas.T
    va = g.A_a * y + g.V_a0
    vb = g.A_b * (g.L - y) + g.V_b0
    fp = pa * g.A_a - pb * g.A_b - gas.P_atm * g.A_rod
    ff = _friction(y, v, fp, params)[0]
    return np.array([v, (fp - ff) / g.M,
                     (krt * ma - gas.K * g.A_a * v * pa) / va,
                     (krt * mb + gas.K * g.A_b * v * pb) / vb])


def jacobians(x: np.ndarray, u: np.ndarray, params: SystemParams = DEFAULT_PARAMS
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(f(x, u), df/dx (4x4), df/du (4x2))`` of :func:`continuous_dynamics`, analytic."""
    g, gas = params.geometry, params.gas
    y, v, pa, pb = (float(s) for s in x)
    ma, mb = (float(s) for s in u)
    K, krt = gas.K, gas.K * gas.R * gas.T
    va = g.A_a * y + g.V_a0
    vb = g.A_b * (g.L - y) + g.V_b0
    fp = pa * g.A_a - pb * g.A_b - gas.P_atm * g.A_rod
    ff, dfy, dfv = _friction(y, v, fp, params)
    na = krt * ma - K * g.A_a * v * pa
    nb = krt * mb + K * g.A_b * v * pb
    f = np.array([v, (fp - ff) / g.M, na / va, nb / vb])
    jx = np.zeros((4, 4))
    jx[0, 1] = 1.0
    jx[1, 0] = -dfy / g.M
    jx[1, 1] = -dfv / g.M
    jx[1, 2] = g.A_a / g.M
    jx[1, 3] = -g.A_b / g.M
    jx[2, 0] = -na * g.A_a / va ** 2          # dVa/dy = A_a
    jx[2, 1] = -K * g.A_a * pa / va
    jx[2, 2] = -K * g.A_a * v / va
    jx[3, 0] = nb * g.A_b / vb ** 2           # dVb/dy = -A_b
    jx[3, 1] = K * g.A_b * pb / vb
    jx[3, 3] = K * g.A_b * v / vb
    ju = np.zeros((4, 2))
    ju[2, 0] = krt / va
    ju[3, 1] = krt / vb
    return f, jx, ju


def input_bounds(meas: Measurement, circuit: str, params: SystemParams = DEFAULT_PARAMS,
                 exhaust_margin_Pa: float = 2e3) -> np.ndarray:
    """Largest mass flow of M2, M3, M4, M5 at the measured pressures [kg/s], each >= 0.

    DPC charge: the pump at its running speed into the chamber (SPEC 2.6;
    0 at or above the stall pressure). VC charge: the charge valve from the
    tank (SPEC 2.4; 0 unless the tank is above the chamber). Exhaust: the
    exhaust valve to atmosphere, 0 within ``exhaust_margin_Pa`` [Pa] of it.
    """
    p, gas = params, params.gas
    pa, pb = float(meas.pa), float(meas.pb)
    if circuit == "DPC":
        ca = (float(pump_mass_flow(p.pumps.A.speed_setpoint_rpm, pa, p.pumps.A))
              if pa < p.pumps.A.stall_pressure else 0.0)
        cb = (float(pump_mass_flow(p.pumps.B.speed_setpoint_rpm, pb, p.pumps.B))
              if pb < p.pumps.B.stall_pressure else 0.0)
    else:
        pt = float(meas.pt)
        ca = float(valve_mass_flow(pt, pa, p.valves.CV1, gas=gas)) if pt > pa else 0.0
        cb = float(valve_mass_flow(pt, pb, p.valves.CV2, gas=gas)) if pt > pb else 0.0
    lim = gas.P_atm + exhaust_margin_Pa
    ea = float(valve_mass_flow(pa, gas.P_atm, p.valves.EV1, gas=gas)) if pa > lim else 0.0
    eb = float(valve_mass_flow(pb, gas.P_atm, p.valves.EV2, gas=gas)) if pb > lim else 0.0
    return np.maximum(np.array([ca, cb, ea, eb]), 0.0)


def mode_energy(meas: Measurement, circuit: str, ubar: np.ndarray,
                params: SystemParams = DEFAULT_PARAMS) -> np.ndarray:
    """Electrical energy of M2, M3, M4, M5 held for one sample [J] (the energy proxy).

    Valve coil at its steady power (SPEC 2.5); DPC charge adds the pump's
    power at its running speed and the chamber pressure (SPEC 2.6); VC
    charge adds the energy pump A spends per kilogram of air at the tank
    pressure times the air drawn, ``ubar`` [kg/s] (the refill it causes).
    """
    p, Ts = params, float(params.timing.Ts)
    v = p.valves
    e = np.array([v.CV1.power_W, v.CV2.power_W, v.EV1.power_W, v.EV2.power_W]) * Ts
    if circuit == "DPC":
        e[0] += float(pump_power(p.pumps.A.speed_setpoint_rpm, float(meas.pa), p.pumps.A)) * Ts
        e[1] += float(pump_power(p.pumps.B.speed_setpoint_rpm, float(meas.pb), p.pumps.B)) * Ts
    else:
        pt, n = float(meas.pt), p.pumps.A.speed_setpoint_rpm
        q = float(pump_mass_flow(n, pt, p.pumps.A)) if pt < p.pumps.A.stall_pressure else 0.0
        j_per_kg = float(pump_power(n, pt, p.pumps.A)) / q if q > 0.0 else 0.0
        e[0] += j_per_kg * ubar[0] * Ts
        e[1] += j_per_kg * ubar[1] * Ts
    return e


@dataclass(frozen=True)
class LinearModel:
    """Affine discrete model in deviation from the linearisation point ``x0``.

    ``dx[k+1] = Ad dx[k] + Bd d[k] + g`` with ``dx = x - x0`` [SI], ``d`` the
    four duties; exact zero-order hold of ``d(dx)/dt = Jx dx + Ju G d + f0``.
    """

    x0: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    g: np.ndarray


def expm_small(M: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix: Taylor series of order 10 after scaling by
    ``2^-s`` so that the 1-norm is below 1/2, then ``s`` squarings (truncation error below
    ``0.5^11 / 11! ~ 1e-11`` relative). It replaces :func:`scipy.linalg.expm`, whose Pade
    solve goes through multi-threaded LAPACK and took ~10 ms on a loaded 2-core machine
    (measured) instead of ~0.08 ms single-threaded."""
    nrm = float(np.max(np.sum(np.abs(M), axis=0)))
    s = max(0, int(math.ceil(math.log2(nrm / 0.5)))) if nrm > 0.5 else 0
    A = M / (2.0 ** s)
    n = M.shape[0]
    E = np.eye(n)
    term = np.eye(n)
    for k in range(1, 11):
        term = term @ A / k
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


def discretise(x0: np.ndarray, ubar: np.ndarray, Ts: float, params: SystemParams = DEFAULT_PARAMS
               ) -> LinearModel:
    """Linearise at ``x0`` (zero flow) and discretise exactly over ``Ts`` [s]."""
    f0, jx, ju = jacobians(x0, np.zeros(2), params)
    G = np.array([[ubar[0], 0.0, -ubar[2], 0.0],
                  [0.0, ubar[1], 0.0, -ubar[3]]])
    # in the scaled state s = dx / STATE_SCALE: entries of order 1..100 instead of up to 1e6
    # (scaling and squaring of expm is far cheaper and more accurate on a balanced matrix)
    S = STATE_SCALE
    M = np.zeros((9, 9))
    M[:4, :4] = jx * S[None, :] / S[:, None]
    M[:4, 4:8] = (ju @ G) / S[:, None]
    M[:4, 8] = f0 / S
    E = expm_small(M * Ts)
    return LinearModel(np.asarray(x0, float), E[:4, :4] * S[:, None] / S[None, :],
                       E[:4, 4:8] * S[:, None], E[:4, 8] * S)


def pwm_schedule(duties: np.ndarray, N: int, min_on: int) -> list[int]:
    """Modes for one PWM period of ``N`` samples from the four duties of M2..M5.

    Each duty gets ``floor(d N + 1/2)`` on-samples (0 below ``min_on``), the
    PID-PWM rule (:meth:`pneumpc.control.pid.PIDPWMController.pulse_samples`);
    the modes follow one another in order of decreasing duty, M1 for the
    rest; if rounding gave more than ``N`` on-samples, the smallest pulses
    are shortened.
    """
    d = np.clip(np.asarray(duties, float), 0.0, 1.0)
    n = np.floor(d * N + 0.5).astype(int)
    n[n < min_on] = 0
    order = sorted(range(4), key=lambda i: (-d[i], i))
    while n.sum() > N:
        for i in reversed(order):
            if n[i] > 0:
                n[i] -= 1
                if 0 < n[i] < min_on:
                    n[i] = 0
                break
    out: list[int] = []
    for i in order:
        out += [ACTIVE_MODES[i]] * int(n[i])
    return out + [M1] * (N - len(out))


# --------------------------------------------------------------------------
# the QP
# --------------------------------------------------------------------------


class QPProblem:
    """The sparse QP of one sample and its OSQP workspace (set up once, updated each sample).

    Variables ``z = (s_1..s_N, d_0..d_{N-1})``: scaled state deviations
    ``s_j = (x_j - x0) / STATE_SCALE`` and the duties. Constraints: the
    model rows ``s_{j+1} - A s_j - B d_j = g`` (``s_1 - B d_0 = A s_0 + g``),
    ``0 <= d <= 1`` and ``0 <= sum d_j <= 1``. ``0.5 z'Pz + q'z`` is the cost
    of the module docstring up to a constant.

    Parameters
    ----------
    horizon : int
        N [samples].
    config : MPCConfig
        Weights and solver tolerances.
    **settings
        Further OSQP settings, overriding the controller's (e.g. ``polishing=True``
        for a high-accuracy reference solve).
    """

    def __init__(self, horizon: int, config: MPCConfig, **settings: Any) -> None:
        import osqp  # optional dependency (extra "mpc", in "all")

        N = int(horizon)
        self.N, self.config = N, config
        self.nx, self.nd = 4 * N, 4 * N
        n = self.nx + self.nd
        S = STATE_SCALE
        # --- cost: diagonal tracking terms on the states, duty and duty-rate terms
        P = sp.lil_matrix((n, n))
        for j in range(N):
            P[4 * j, 4 * j] = 2.0 * config.w_y * S[0] ** 2
            P[4 * j + 1, 4 * j + 1] = 2.0 * config.w_v * S[1] ** 2
        base = self.nx
        for j in range(N):
            for i in range(4):
                k = base + 4 * j + i
                P[k, k] = 2.0 * config.w_u + 2.0 * config.w_du * (1.0 if j == N - 1 else 2.0)
                if j + 1 < N:
                    P[k, k + 4] = -2.0 * config.w_du
                    P[k + 4, k] = -2.0 * config.w_du
        self.P = sp.triu(P.tocsc(), format="csc")
        # --- constraints, fixed sparsity: every entry of A (4x4) and B (4x4) is structural
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        r4, c4 = np.meshgrid(np.arange(4), np.arange(4), indexing="ij")
        r4, c4 = r4.ravel(), c4.ravel()
        # identity on s_{j+1}: rows 4j..4j+3, cols 4j..4j+3
        for j in range(N):
            rows.append(4 * j + np.arange(4))
            cols.append(4 * j + np.arange(4))
        self._n_eye = 4 * N
        for j in range(1, N):   # -A on s_j in the rows of s_{j+1}
            rows.append(4 * j + r4)
            cols.append(4 * (j - 1) + c4)
        self._n_a = 16 * (N - 1)
        for j in range(N):      # -B on d_j in the rows of s_{j+1}
            rows.append(4 * j + r4)
            cols.append(base + 4 * j + c4)
        self._n_b = 16 * N
        m_eq = 4 * N
        rows.append(m_eq + np.arange(4 * N))            # 0 <= d <= 1
        cols.append(base + np.arange(4 * N))
        rows.append(m_eq + 4 * N + np.repeat(np.arange(N), 4))   # 0 <= sum d_j <= 1
        cols.append(base + np.arange(4 * N))
        self._n_box = 8 * N
        self.m = m_eq + 5 * N
        self._rows = np.concatenate(rows)
        self._cols = np.concatenate(cols)
        self._order = np.lexsort((self._rows, self._cols))  # COO position -> CSC position
        self._const = np.ones(self._n_box)
        vals = self._values(np.ones((4, 4)), np.ones((4, 4)))
        self.A = sp.csc_matrix((vals[self._order], (self._rows[self._order], self._cols[self._order])),
                               shape=(self.m, n))
        if self.A.nnz != vals.size:  # pragma: no cover - a construction error, not an input one
            raise AssertionError("QP constraint pattern has duplicate entries")
        self.l = np.zeros(self.m)
        self.u = np.zeros(self.m)
        self.u[m_eq:] = 1.0
        self.q = np.zeros(n)
        self.solver = osqp.OSQP()
        # adaptive_rho_interval: rho is re-estimated every 25 iterations, not after a fraction of
        # the setup *time* (OSQP's default), so the iterates, hence the modes, do not depend on
        # the machine's load (D-B11). adaptive_rho_tolerance 1.5 (OSQP: 5): rho follows the
        # residual ratio more closely; check_dualgap off: OSQP 1.x's extra duality-gap test on
        # top of the primal and dual residual tests of the OSQP paper. With the primal-dual
        # warm start (warm_start_shifted) they cut the ADMM iterations at N = 20 from median
        # 40 / p99 180 / max 290 (DPC) and 30 / 120 / 760 (VC) to 30 / 90 / 110 and 20 / 60 / 320
        # at the same solution accuracy (D-B12)
        opts = dict(verbose=False, warm_starting=True, polishing=False, eps_abs=config.qp_eps,
                    eps_rel=config.qp_eps, max_iter=config.qp_max_iter, check_termination=10,
                    adaptive_rho_interval=25, adaptive_rho_tolerance=1.5, check_dualgap=False)
        opts.update(settings)
        self.solver.setup(self.P, self.q, self.A, self.l, self.u, **opts)
        self._solved = osqp.SolverStatus.OSQP_SOLVED
        self._inaccurate = osqp.SolverStatus.OSQP_SOLVED_INACCURATE
        self.last_x: np.ndarray | None = None
        self.last_y: np.ndarray | None = None
        self.Ax = self.A.data.copy()             # the constraint values last loaded
        self.warm_x: np.ndarray | None = None    # the primal warm start last given
        self.warm_y: np.ndarray | None = None    # the dual warm start last given

    def load(self, Ax: np.ndarray, q: np.ndarray, l: np.ndarray, u: np.ndarray,
             warm_x: np.ndarray | None, warm_y: np.ndarray | None = None) -> None:
        """Load recorded data (``Ax``, ``q``, ``l``, ``u``, warm start) as they were at a sample,
        to time the same solve again (the benchmark's replay). The matrix is loaded before the
        vectors and the data before the warm start, as :meth:`update` and
        :meth:`MPCController._law` do (the replay then repeats the loop's solves iteration for
        iteration)."""
        self.solver.update(Ax=Ax)
        self.solver.update(q=q, l=l, u=u)
        if warm_x is not None:
            if warm_y is not None:
                self.solver.warm_start(x=warm_x, y=warm_y)
            else:
                self.solver.warm_start(x=warm_x)

    def _values(self, As: np.ndarray, Bs: np.ndarray) -> np.ndarray:
        N = self.N
        return np.concatenate([np.ones(self._n_eye), np.tile(-As.ravel(), N - 1),
                               np.tile(-Bs.ravel(), N), self._const])

    def update(self, model: LinearModel, s0: np.ndarray, r: np.ndarray, rdot: np.ndarray,
               d_prev: np.ndarray, energy: np.ndarray) -> None:
        """Load one sample's data.

        Parameters
        ----------
        model : LinearModel
            Deviation model about ``x0`` [SI].
        s0 : array, (4,)
            Scaled deviation of the state at the start of the horizon [-].
        r, rdot : arrays, (N,)
            Position [m] and rate [m/s] references of steps 1..N.
        d_prev : array, (4,)
            Duties of the previous sample (the rate term's start) [-].
        energy : array, (4,)
            Energy of each mode at full duty for one sample [J].
        """
        S, c, N = STATE_SCALE, self.config, self.N
        As = model.Ad * (1.0 / S)[:, None] * S[None, :]
        Bs = model.Bd / S[:, None]
        gs = model.g / S
        self.Ax = self._values(As, Bs)[self._order]
        self.solver.update(Ax=self.Ax)
        self.l[:4] = self.u[:4] = As @ s0 + gs
        self.l[4:4 * N] = self.u[4:4 * N] = np.tile(gs, N - 1)
        x0 = model.x0
        q = self.q
        q[:] = 0.0
        q[0:self.nx:4] = -2.0 * c.w_y * S[0] * (np.asarray(r) - x0[0])
        q[1:self.nx:4] = -2.0 * c.w_v * S[1] * (np.asarray(rdot) - x0[1])
        q[self.nx:] = np.tile(c.w_e * np.asarray(energy), N)
        q[self.nx:self.nx + 4] += -2.0 * c.w_du * np.asarray(d_prev)
        self.solver.update(q=q, l=self.l, u=self.u)

    def solve(self) -> tuple[bool, np.ndarray, str, int, float]:
        """``(ok, duties (N, 4), status, iterations, wall ms)``; ok is False on a failure."""
        t0 = time.perf_counter()
        res = self.solver.solve(raise_error=False)
        ms = (time.perf_counter() - t0) * 1e3
        st = res.info.status_val
        ok = st in (self._solved, self._inaccurate) and bool(np.all(np.isfinite(res.x)))
        d = np.asarray(res.x[self.nx:]).reshape(self.N, 4) if ok else np.zeros((self.N, 4))
        if ok:
            self.last_x = np.array(res.x)
            self.last_y = np.array(res.y)
        return ok, d, str(res.info.status), int(res.info.iter), ms

    def warm_start_shifted(self, shift_s: np.ndarray, model: LinearModel | None = None,
                           s0: np.ndarray | None = None) -> None:
        """Warm start from the last solution moved one sample on: duties shifted (the last
        step's repeated); states re-expressed about the new linearisation point (``shift_s`` =
        old x0 - new x0, scaled) or, given the new ``model`` and start ``s0`` (scaled), simulated
        with them from the shifted duties, so that the start satisfies the new model rows; and
        the multipliers of every constraint row block (model rows, duty bounds, duty sums)
        shifted one step likewise, the last step's repeated (D-B12)."""
        if self.last_x is None:
            return
        N = self.N
        z = self.last_x
        s = z[:self.nx].reshape(N, 4)
        d = z[self.nx:].reshape(N, 4)
        d_new = np.vstack([d[1:], d[-1:]])
        if model is not None and s0 is not None:
            S = STATE_SCALE
            As = model.Ad * (1.0 / S)[:, None] * S[None, :]
            Bs = model.Bd / S[:, None]
            gs = model.g / S
            s_new = np.empty((N, 4))
            sj = np.asarray(s0, float)
            for j in range(N):
                sj = As @ sj + Bs @ d_new[j] + gs
                s_new[j] = sj
        else:
            s_new = np.vstack([s[1:], s[-1:]]) + shift_s[None, :]
        self.warm_x = np.concatenate([s_new.ravel(), d_new.ravel()])
        if self.last_y is None:
            self.warm_y = None
            self.solver.warm_start(x=self.warm_x)
            return
        y = self.last_y
        blocks = (y[:4 * N].reshape(N, 4), y[4 * N:8 * N].reshape(N, 4), y[8 * N:].reshape(N, 1))
        self.warm_y = np.concatenate([np.vstack([b[1:], b[-1:]]).ravel() for b in blocks])
        self.solver.warm_start(x=self.warm_x, y=self.warm_y)


# --------------------------------------------------------------------------
# the controller
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class MPCInfo(BaselineInfo):
    """:class:`~pneumpc.control.baseline.BaselineInfo` plus the QP's account.

    Attributes
    ----------
    qp_status : str
        OSQP's status ("solved", ...; "" if no QP was solved).
    qp_iter : int
        ADMM iterations.
    qp_ms : float
        Wall time of the OSQP solve alone [ms] (``solve_ms`` adds the linearisation).
    duties : tuple
        First-step duties of M2, M3, M4, M5 [-].
    """

    qp_status: str = ""
    qp_iter: int = 0
    qp_ms: float = math.nan
    duties: tuple = (math.nan,) * 4


class MPCController(BaselineController):
    """Conventional linear MPC with a PWM modulator (module docstring), either circuit.

    Parameters
    ----------
    config : MPCConfig
    params : SystemParams, optional
        The controller's model parameters; if omitted, the default reading's
        (:func:`pneumpc.params.reading_params`, SPEC 17.3).
    circuit : {"DPC", "VC"}
    """

    kind = "mpc"
    _config_cls = MPCConfig

    def __init__(self, config: MPCConfig, params: SystemParams | None = None, circuit: str = "DPC", *,
                 variant: str = DEFAULT_VARIANT) -> None:
        self.qp = QPProblem(config.horizon, config) if isinstance(config, MPCConfig) else None
        super().__init__(config, params, circuit, variant=variant)

    @property
    def window_length(self) -> int:
        """Setpoints needed per step: ``yd(t_k + j Ts)`` for ``j = 0..lookahead + horizon``."""
        return self.lookahead + self.config.horizon + 1

    def _reset_law(self) -> None:
        self.N_pwm = self.config.pwm_samples(self.Ts)
        self._phase = 0
        self._schedule: list[int] = [M1] * self.N_pwm
        self._past: deque[int] = deque([M1] * self.lookahead, maxlen=max(self.lookahead, 1))
        self._d_prev = np.zeros(4)
        self._x0_prev: np.ndarray | None = None
        self._extra: dict[str, Any] = {}
        self._win = np.zeros(0)
        self._p_prev: tuple[float, float] | None = None
        tau = 1.0 / (2.0 * math.pi * self.params.timing.pressure_filter_hz)
        self._lag_a = math.exp(-self.Ts / tau)
        if self.qp is not None:
            self.qp.last_x = None
            self.qp.last_y = None

    def _window(self, setpoint_window: object) -> np.ndarray:
        self._win = super()._window(setpoint_window)
        return self._win

    def _on_fallback(self) -> None:
        # a rejected sample cancels the rest of the pulse; M1 is what was commanded
        self._p_prev = None
        self._schedule = [M1] * self.N_pwm
        self._phase = (self._phase + 1) % self.N_pwm
        self._past.append(M1)
        self._extra = {}

    def step(self, meas: Measurement, setpoint_window: Sequence[float] | np.ndarray,
             pump_on: bool = False) -> int:
        """Choose the mode (1..5) at ``meas.t`` (see :meth:`BaselineController.step`).

        A QP failure gives M1 with OSQP's status in ``last_solve.fallback``.
        """
        self._extra = {}
        mode = super().step(meas, setpoint_window, pump_on)
        info = self.last_solve
        extra = self._extra
        self.last_solve = MPCInfo(**{f.name: getattr(info, f.name) for f in fields(BaselineInfo)},
                                  **{k: v for k, v in extra.items() if k != "fallback"})
        if extra.get("fallback") and not info.fallback:
            self.last_solve = dataclasses.replace(self.last_solve, fallback=extra["fallback"])
        return mode

    def observe(self, meas: Measurement, mode: int, pump_on: bool = False) -> None:
        """Record a sample commanded by someone else (the VC pre-charge)."""
        super().observe(meas, mode, pump_on)
        self._past.append(int(mode))

    def _on_overruled(self, mode: int) -> None:
        # the delay compensation (predict_start) replays what was applied, not what was chosen
        self._past[-1] = mode

    def predict_start(self, model: LinearModel) -> np.ndarray:
        """Deviation of the state after the actuation delay [SI]: the linear model driven by
        the modes already commanded in the last ``lookahead`` samples."""
        dx = np.zeros(4)
        past = list(self._past)[-self.lookahead:] if self.lookahead else []
        for m in past:
            d = np.zeros(4)
            if m in ACTIVE_MODES:
                d[ACTIVE_MODES.index(m)] = 1.0
            dx = model.Ad @ dx + model.Bd @ d + model.g
        return dx

    def _law(self, meas: Measurement, y: float, v: float, r: float, rdot: float, a: float,
             rddot: float) -> tuple[int, float, int]:
        c, N, L_ = self.config, self.config.horizon, self.lookahead
        pa, pb = float(meas.pa), float(meas.pb)
        if c.sensor_lag_compensation:
            # invert the sensors' first-order RC filter (as DVMPC's option, D-B8)
            a, prev = self._lag_a, self._p_prev
            self._p_prev = (pa, pb)
            if prev is not None:
                pa, pb = (pa - a * prev[0]) / (1.0 - a), (pb - a * prev[1]) / (1.0 - a)
        x0 = np.array([y, v, pa, pb])
        ubar = input_bounds(dataclasses.replace(meas, pa=pa, pb=pb), self.circuit, self.params,
                            c.exhaust_margin_Pa)
        model = discretise(x0, ubar, self.Ts, self.params)
        s0 = self.predict_start(model) / STATE_SCALE
        win = self._win
        rr = win[L_ + 1:L_ + N + 1]
        rd = np.clip(np.diff(win[L_:L_ + N + 1]) / self.Ts, -RATE_LIMIT, RATE_LIMIT)
        energy = mode_energy(meas, self.circuit, ubar, self.params) if c.w_e > 0.0 else np.zeros(4)
        # the data first, then the warm start: OSQP scales a warm start with the scaling in force
        # when it is given, and a matrix update re-scales (D-B12)
        self.qp.update(model, s0, rr, rd, self._d_prev, energy)
        if self._x0_prev is not None:
            self.qp.warm_start_shifted((self._x0_prev - x0) / STATE_SCALE, model, s0)
        ok, duties, status, iters, qp_ms = self.qp.solve()
        self._x0_prev = x0
        d0 = duties[0]
        if not ok:
            self._on_fallback()
            self._d_prev = np.zeros(4)
            self._extra = dict(qp_status=status, qp_iter=iters, qp_ms=qp_ms,
                               fallback=f"QP not solved (OSQP status {status!r}, {iters} iterations)")
            return M1, math.nan, 0
        self._extra = dict(qp_status=status, qp_iter=iters, qp_ms=qp_ms, duties=tuple(float(x) for x in d0))
        self._d_prev = d0
        if self._phase == 0:
            self._schedule = pwm_schedule(d0, self.N_pwm, c.min_on_samples)
        mode = self._schedule[self._phase]
        self._phase = (self._phase + 1) % self.N_pwm
        self._past.append(mode)
        # signal: net duty towards +y (M2, M5 push +y; M3, M4 push -y); level: signed on-samples
        net = float(d0[0] + d0[3] - d0[1] - d0[2])
        level = sum(1 for m in self._schedule if m in (M2, M5)) - sum(1 for m in self._schedule if m in (M3, M4))
        return mode, net, level
