"""On/off valves: ISO 6358 mass flow (SPEC 2.4) and coil power (SPEC 2.5)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from pneumpc.errors import PneumpcConfigError
from pneumpc.models._broadcast import broadcast_apply
from pneumpc.params import DEFAULT_PARAMS, VALVE_NAMES, Gas, ValveParams, ValveSet

__all__ = [
    "iso6358_flow",
    "valve_mass_flow",
    "coil_power_step",
    "valve_power_trace",
    "valve_energy",
]


@njit(cache=True)
def iso6358_flow(p_up, p_down, c_choked, c_unchoked, b, rho0, T0, T1):  # pragma: no cover - compiled
    """Mass flow through an orifice, ISO 6358 with separate conductances (SPEC 2.4).

    Parameters
    ----------
    p_up, p_down : float
        Pressures on the supply and the receiving side [Pa, absolute]. If
        ``p_down > p_up`` the flow reverses and the result is negative.
    c_choked, c_unchoked : float
        Sonic (choked) and subsonic conductances [m^3/(s Pa)].
    b : float
        Critical pressure ratio [-], in (0, 1).
    rho0, T0, T1 : float
        Reference density [kg/m^3], reference and upstream temperature [K].

    Returns
    -------
    float
        Mass flow from ``p_up`` to ``p_down`` [kg/s].
    """
    sign = 1.0
    p1 = p_up
    p2 = p_down
    if p2 > p1:  # reverse flow: swap roles, negative sign (SPEC 2.4)
        sign = -1.0
        p1 = p_down
        p2 = p_up
    if p1 <= 0.0:
        return 0.0
    r = p2 / p1
    k = p1 * rho0 * math.sqrt(T0 / T1)
    if r <= b:  # choked branch
        return sign * c_choked * k
    x = (r - b) / (1.0 - b)  # corrected unchoked branch [resolved]: zero flow at r = 1
    return sign * c_unchoked * k * math.sqrt(max(0.0, 1.0 - x * x))


@njit(cache=True)
def _valve_flow_loop(p_up, p_down, cc, cu, b, rho0, T0, T1, out):  # pragma: no cover - compiled
    for i in range(out.size):
        out[i] = iso6358_flow(p_up[i], p_down[i], cc, cu, b, rho0, T0, T1)


def _resolve_valve(valve: Any, valves: ValveSet | None) -> ValveParams:
    if isinstance(valve, ValveParams):
        return valve
    if isinstance(valve, str):
        return (valves if valves is not None else DEFAULT_PARAMS.valves).by_name(valve)
    raise PneumpcConfigError(
        f"valve must be one of {', '.join(VALVE_NAMES)} or a ValveParams object, got {valve!r}"
    )


def valve_mass_flow(
    p_up: Any,
    p_down: Any,
    valve: str | ValveParams = "CV1",
    *,
    gas: Gas | None = None,
    valves: ValveSet | None = None,
) -> Any:
    """Mass flow through one of the rig's valves (SPEC 2.4, SPEC 10.1).

    Parameters
    ----------
    p_up : numeric
        Upstream pressure: the supply for a charge valve, the chamber for an
        exhaust valve [Pa, absolute].
    p_down : numeric
        Downstream pressure: the chamber for a charge valve, the atmosphere
        for an exhaust valve [Pa, absolute].
    valve : {"CV1", "CV2", "EV1", "EV2"} or ValveParams
        Which valve, by name (published parameters) or as a parameter object.
    gas : Gas, optional
        Reference density and temperatures; defaults of SPEC 2.1.
    valves : ValveSet, optional
        Where to look a valve name up; the published set by default.

    Returns
    -------
    numeric
        Mass flow from ``p_up`` to ``p_down`` [kg/s]; negative when
        ``p_down > p_up`` (reverse flow). Arrays broadcast.
    """
    v = _resolve_valve(valve, valves)
    g = gas if gas is not None else DEFAULT_PARAMS.gas
    return broadcast_apply(
        _valve_flow_loop, p_up, p_down,
        extra=(v.c_choked, v.c_unchoked, v.b, g.rho0, g.T0, g.T1),
    )


@njit(cache=True)
def coil_power_step(p_prev, command, power_ss, decay):  # pragma: no cover - compiled
    """One sample of the coil power filter (SPEC 2.5).

    ``p[k] = decay * p[k-1] + (1 - decay) * P_ss * u[k]``

    Parameters
    ----------
    p_prev : float
        Coil power at the previous sample [W].
    command : float
        Valve command at this sample, 1 (on) or 0 (off) [-].
    power_ss : float
        Steady-state coil power [W].
    decay : float
        Per-sample decay ``exp(-Ts/tau)`` [-] (0.72 published).

    Returns
    -------
    float
        Coil power at this sample [W].
    """
    return decay * p_prev + (1.0 - decay) * power_ss * command


def valve_power_trace(
    commands: Any, valves: ValveSet | None = None, p0: Any = None
) -> np.ndarray:
    """Coil power of the four valves over a command sequence (SPEC 2.5).

    Parameters
    ----------
    commands : array_like, shape (N, 4)
        Valve commands (0/1) per sample, columns CV1, CV2, EV1, EV2 [-].
    valves : ValveSet, optional
        Steady-state powers and decay; published defaults if omitted.
    p0 : array_like, shape (4,), optional
        Coil power before the first sample [W]; zeros by default.

    Returns
    -------
    ndarray, shape (N, 4)
        Coil power per valve per sample [W].
    """
    from scipy.signal import lfilter  # imported here: keeps `import pneumpc` fast

    vs = valves if valves is not None else DEFAULT_PARAMS.valves
    u = np.asarray(commands, dtype=np.float64)
    if u.ndim != 2 or u.shape[1] != 4:
        raise PneumpcConfigError(
            f"commands must have shape (N, 4) (columns CV1, CV2, EV1, EV2), got {u.shape}"
        )
    a = vs.coil_decay
    p_ss = np.array([vs.by_name(n).power_W for n in VALVE_NAMES])
    start = np.zeros(4) if p0 is None else np.asarray(p0, dtype=np.float64)
    # first-order IIR p[k] = a p[k-1] + (1-a) x[k]; zi carries the initial state
    out, _ = lfilter([1.0 - a], [1.0, -a], u * p_ss, axis=0, zi=(a * start)[None, :])
    return out


def valve_energy(powers: Any, Ts: float, charge_only: bool = False) -> Any:
    """Valve electrical energy per sample, ``E_v[k] = sum_i p_i[k] * Ts`` (SPEC 2.5).

    Parameters
    ----------
    powers : array_like, shape (..., 4)
        Coil powers CV1, CV2, EV1, EV2 [W].
    Ts : float
        Sample period [s].
    charge_only : bool
        If True return ``E_cv`` (CV1 + CV2 only).

    Returns
    -------
    numeric
        Energy per sample [J].
    """
    p = np.asarray(powers, dtype=np.float64)
    cols = p[..., :2] if charge_only else p
    return cols.sum(axis=-1) * Ts
