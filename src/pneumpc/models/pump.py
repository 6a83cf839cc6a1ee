"""Pumps: motor speed ARX, mass flow and electrical power (SPEC 2.6)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from pneumpc.errors import PneumpcConfigError
from pneumpc.models._broadcast import broadcast_apply
from pneumpc.params import DEFAULT_PARAMS, ARXParams, PumpParams

__all__ = [
    "poly9",
    "pump_flow_kernel",
    "pump_power_kernel",
    "pump_mass_flow",
    "pump_power",
    "arx_step",
    "arx_simulate",
    "power_bound_for_peak",
    "time_scaled_arx",
]


@njit(cache=True)
def poly9(c, n, P):  # pragma: no cover - compiled
    """The 9-term polynomial of SPEC 2.6 in normalised speed ``n`` and pressure ``P``.

    Term order: 1, n, n^2, P, P^2, nP, n^2 P, n P^2, n^2 P^2.
    """
    n2 = n * n
    P2 = P * P
    return (c[0] + c[1] * n + c[2] * n2 + c[3] * P + c[4] * P2
            + c[5] * n * P + c[6] * n2 * P + c[7] * n * P2 + c[8] * n2 * P2)


@njit(cache=True)
def pump_flow_kernel(speed_rpm, p_out, coeffs, n_min, n_max, P_min, P_max):  # pragma: no cover
    """Pump mass flow [kg/s] at ``speed_rpm`` [RPM] and outlet pressure ``p_out`` [Pa].

    ``mdot = max(0, m*(n*, P*)) * (P_max - P_min) / 100`` (SPEC 2.6); exactly
    zero at or below ``n_min`` (docs/decisions.md D-F1: the fit is constrained to zero
    at zero speed, its ~1e-22 residue terms are not physical flow).
    """
    if speed_rpm <= n_min:
        return 0.0
    ns = (speed_rpm - n_min) / (n_max - n_min)
    Ps = (p_out - P_min) / (P_max - P_min)
    m = poly9(coeffs, ns, Ps) * (P_max - P_min) / 100.0
    return m if m > 0.0 else 0.0


@njit(cache=True)
def pump_power_kernel(speed_rpm, p_out, coeffs, n_min, n_max, P_min, P_max, w_min, w_max):  # pragma: no cover
    """Pump electrical power [W]: ``p*(n*, P*) * (p_max - p_min) + p_min`` (SPEC 2.6).

    Equal to ``p_min`` at or below ``n_min`` (the motor is off; docs/decisions.md D-F1).
    """
    if speed_rpm <= n_min:
        return w_min
    ns = (speed_rpm - n_min) / (n_max - n_min)
    Ps = (p_out - P_min) / (P_max - P_min)
    return poly9(coeffs, ns, Ps) * (w_max - w_min) + w_min


@njit(cache=True)
def _flow_loop(n, p, coeffs, n_min, n_max, P_min, P_max, out):  # pragma: no cover
    for i in range(out.size):
        out[i] = pump_flow_kernel(n[i], p[i], coeffs, n_min, n_max, P_min, P_max)


@njit(cache=True)
def _power_loop(n, p, coeffs, n_min, n_max, P_min, P_max, w_min, w_max, out):  # pragma: no cover
    for i in range(out.size):
        out[i] = pump_power_kernel(n[i], p[i], coeffs, n_min, n_max, P_min, P_max, w_min, w_max)


def _resolve_pump(pump: Any) -> PumpParams:
    if isinstance(pump, PumpParams):
        return pump
    if isinstance(pump, str):
        return DEFAULT_PARAMS.pumps.by_name(pump)
    raise PneumpcConfigError(f"pump must be 'A', 'B' or a PumpParams object, got {pump!r}")


def pump_mass_flow(speed_rpm: Any, p_out: Any, pump: str | PumpParams = "A") -> Any:
    """Pump mass flow (SPEC 2.6, SPEC 10.1).

    Parameters
    ----------
    speed_rpm : numeric
        Motor speed [RPM].
    p_out : numeric
        Outlet pressure: the chamber (DPC) or the tank (VC) [Pa, absolute].
    pump : {"A", "B"} or PumpParams
        Which pump (published polynomials and calibrated bounds) or a
        parameter object.

    Returns
    -------
    numeric
        Mass flow into the outlet [kg/s], never negative; 0 at zero speed.
    """
    pp = _resolve_pump(pump)
    return broadcast_apply(
        _flow_loop, speed_rpm, p_out,
        extra=(np.asarray(pp.flow_coeffs), pp.n_min, pp.n_max, pp.P_min, pp.P_max),
    )


def pump_power(speed_rpm: Any, p_out: Any, pump: str | PumpParams = "A") -> Any:
    """Pump electrical power (SPEC 2.6, SPEC 10.1).

    Parameters
    ----------
    speed_rpm : numeric
        Motor speed [RPM].
    p_out : numeric
        Outlet pressure [Pa, absolute].
    pump : {"A", "B"} or PumpParams
        Which pump, or a parameter object.

    Returns
    -------
    numeric
        Electrical power drawn by motor and driver [W].
    """
    pp = _resolve_pump(pump)
    return broadcast_apply(
        _power_loop, speed_rpm, p_out,
        extra=(np.asarray(pp.power_coeffs), pp.n_min, pp.n_max, pp.P_min, pp.P_max,
               pp.p_min, pp.p_max),
    )


@njit(cache=True)
def arx_step(n_hist, u_hist, a, b, delay):  # pragma: no cover - compiled
    """One ARX step (SPEC 2.6): ``n[k] = sum a_i n[k-i] + sum b_j u[k-delay-j]``.

    Parameters
    ----------
    n_hist : 1-d array
        Past speeds, most recent first: ``n_hist[0] = n[k-1]`` [RPM].
    u_hist : 1-d array
        Past and present inputs, most recent first: ``u_hist[0] = u[k]``
        [RPM], long enough to reach ``u[k - delay - len(b) + 1]``.
    a, b : 1-d arrays
        Coefficients a1..a_na and b0..b_{nb-1}.
    delay : int
        Input delay [samples].

    Returns
    -------
    float
        ``n[k]`` [RPM].
    """
    s = 0.0
    for i in range(a.size):
        s += a[i] * n_hist[i]
    for j in range(b.size):
        s += b[j] * u_hist[delay + j]
    return s


def arx_simulate(
    u: Any, arx: ARXParams | None = None, n0: Any = None, u0: Any = None
) -> np.ndarray:
    """Simulate the motor ARX over an input sequence (SPEC 2.6).

    Parameters
    ----------
    u : array_like, shape (N,)
        Speed setpoint per sample, ``u[k]`` [RPM].
    arx : ARXParams, optional
        Model; pump A's published model by default.
    n0 : array_like, optional
        Speeds before the first sample, most recent first [RPM]; zeros.
    u0 : array_like, optional
        Inputs before the first sample, most recent first [RPM]; zeros.

    Returns
    -------
    ndarray, shape (N,)
        Speeds ``n[k]`` [RPM].
    """
    m = arx if arx is not None else DEFAULT_PARAMS.pumps.A.arx
    a = np.asarray(m.a, dtype=np.float64)
    b = np.asarray(m.b, dtype=np.float64)
    uu = np.asarray(u, dtype=np.float64).reshape(-1)
    na, nu = a.size, m.delay + b.size
    n_prev = np.zeros(na) if n0 is None else np.asarray(n0, dtype=np.float64)[:na]
    u_prev = np.zeros(nu) if u0 is None else np.asarray(u0, dtype=np.float64)[:nu]
    # the ARX is a linear filter: run it as one with its initial conditions
    from scipy.signal import lfilter, lfiltic

    num = np.concatenate([np.zeros(m.delay), b])
    den = np.concatenate([[1.0], -a])
    zi = lfiltic(num, den, y=n_prev, x=np.pad(u_prev, (0, max(0, nu - u_prev.size))))
    out, _ = lfilter(num, den, uu, zi=zi)
    return out


def power_bound_for_peak(
    pump: PumpParams,
    peak_W: float = 130.0,
    speed_range_rpm: tuple[float, float] = (0.0, 4300.0),
    pressure_range_Pa: tuple[float, float] = (101325.0, 450e3),
    grid: int = 401,
) -> float:
    """The ``p_max`` that makes ``pump`` peak at ``peak_W`` over a range (SPEC 2.6).

    Power is linear in ``p_max`` for ``p_min = 0``:
    ``p = p* (p_max - p_min) + p_min``, so ``p_max = p_min + (peak - p_min)/max p*``.

    Parameters
    ----------
    pump : PumpParams
        Pump whose normalisation bounds (all but p_max) are used.
    peak_W : float
        Measured peak power [W].
    speed_range_rpm, pressure_range_Pa : (float, float)
        Characterisation range [RPM], [Pa].
    grid : int
        Grid points per axis.

    Returns
    -------
    float
        ``p_max`` [W].
    """
    from scipy.optimize import minimize

    c = np.asarray(pump.power_coeffs, dtype=np.float64)
    lo = np.array([speed_range_rpm[0], pressure_range_Pa[0]])
    hi = np.array([speed_range_rpm[1], pressure_range_Pa[1]])

    def p_star(x: np.ndarray) -> np.ndarray:  # x = (n, P) scaled to [0, 1] over the range
        n = lo[0] + x[..., 0] * (hi[0] - lo[0])
        P = lo[1] + x[..., 1] * (hi[1] - lo[1])
        ns = (n - pump.n_min) / (pump.n_max - pump.n_min)
        Ps = (P - pump.P_min) / (pump.P_max - pump.P_min)
        return poly9(c, ns, Ps)

    # coarse grid for the basin, then a bounded polish: the peak can be interior
    g = np.linspace(0.0, 1.0, grid)
    xx = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1)
    vals = p_star(xx)
    i, j = np.unravel_index(np.argmax(vals), vals.shape)
    res = minimize(lambda x: -float(p_star(x)), x0=np.array([g[i], g[j]]),
                   bounds=[(0.0, 1.0), (0.0, 1.0)], method="L-BFGS-B",
                   options={"ftol": 1e-15, "gtol": 1e-12})
    peak_star = max(float(vals[i, j]), -float(res.fun))
    return pump.p_min + (peak_W - pump.p_min) / peak_star


def time_scaled_arx(a: Any, b: Any, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """ARX coefficients of the same motor running ``scale`` times faster (SPEC 16.1, 16.5).

    Each pole ``z`` of ``z^na - a1 z^(na-1) - ... - a_na`` becomes ``z**scale``
    (the pole of the continuous-time mode ``ln(z)/Ts`` scaled by ``scale``,
    sampled again at ``Ts``), so the response keeps its shape (damping
    ratio) on a time axis divided by ``scale``; the input coefficients are
    rescaled so the DC gain ``sum(b) / (1 - sum(a))`` is unchanged, and the
    input delay (in samples) is not touched. ``scale = 1`` returns the
    coefficients unchanged.

    Parameters
    ----------
    a : array_like, shape (na,) or (m, na)
        Autoregressive coefficients ``a1..a_na`` [-] (rows: one motor each;
        trailing zeros are padding).
    b : array_like, shape (nb,) or (m, nb)
        Input coefficients ``b0..b_{nb-1}`` [-].
    scale : float
        Time scale [-], > 0 (2 = twice as fast).

    Returns
    -------
    (a, b) : tuple of ndarray
        The scaled coefficients, shaped as given.

    Raises
    ------
    PneumpcConfigError
        ``scale`` is not positive, or a pole lies on the negative real axis
        (a sampled oscillation at the Nyquist rate has no continuous-time
        counterpart to scale).
    """
    scale = float(scale)
    if not scale > 0.0 or not np.isfinite(scale):
        raise PneumpcConfigError(f"motor time scale = {scale!r} must be a positive number")
    a2 = np.atleast_2d(np.asarray(a, dtype=float)).copy()
    b2 = np.atleast_2d(np.asarray(b, dtype=float)).copy()
    if scale != 1.0:
        for i in range(a2.shape[0]):
            na = int(np.max(np.nonzero(a2[i])[0]) + 1) if np.any(a2[i]) else 0
            if na == 0:
                continue
            gain = b2[i].sum() / (1.0 - a2[i, :na].sum())
            poles = np.roots(np.concatenate([[1.0], -a2[i, :na]])).astype(complex)
            if np.any((np.abs(poles.imag) < 1e-12) & (poles.real <= 0.0)):
                raise PneumpcConfigError(
                    f"the ARX {a2[i, :na].tolist()} has a pole on the negative real axis; "
                    "it cannot be time-scaled (use motor time scale 1)")
            coeffs = np.real(np.poly(poles ** scale))
            a2[i, :na] = -coeffs[1:]
            b2[i] *= gain * (1.0 - a2[i, :na].sum()) / b2[i].sum()
    shape_a, shape_b = np.shape(a), np.shape(b)
    return a2.reshape(shape_a), b2.reshape(shape_b)
