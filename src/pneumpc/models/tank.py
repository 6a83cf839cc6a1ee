"""VC supply tank pressure dynamics, both forms of SPEC 2.3.

The tank's polytropic index ``n_tank`` (``Gas.n_tank``, calibrated to 1.0,
isothermal; docs/assumptions.md A4) takes the place of K in both forms.
"""

from __future__ import annotations

from numba import njit

__all__ = [
    "tank_mass_flow", "tank_dpdt_plant", "tank_dpdt_prediction",
    "tank_mass_flow_nb", "tank_dpdt_plant_nb", "tank_dpdt_prediction_nb",
]


def tank_mass_flow(pump_on, mdot_pump, m1, m3):
    """Net tank inflow ``mdot_t = S_p mdot_pA - (m3 + m1)`` [kg/s] (SPEC 2.3).

    pump_on: S_p (0/1); mdot_pump, m1 (through CV2), m3 (through CV1) [kg/s].
    """
    return pump_on * mdot_pump - (m3 + m1)


def tank_dpdt_plant(mdot_t, n_tank, R, T, V_t, V_t0):
    """Mass-conserving tank derivative ``n R T mdot_t / (V_t + V_t0)`` [Pa/s] (SPEC 2.3, plant form).

    mdot_t net inflow [kg/s], n_tank [-], R [J/(kg K)], T [K], volumes [m^3].
    """
    return n_tank * R * T * mdot_t / (V_t + V_t0)


@njit(cache=True)
def tank_dpdt_prediction_nb(mdot_t, cv1_open, cv2_open, pump_on, Pa, Pb, y, ydot,
                            n_tank, R, T, A_a, A_b, L, V_a0, V_b0, V_t, V_t0):  # pragma: no cover
    """Tank derivative of the controller's prediction model [Pa/s] (SPEC 2.3).

    The tank is lumped with the chamber it feeds: W=1 (CV1 open) with A,
    W=2 (CV2 open) with B, W=3 (no CV open, pump on) alone, otherwise 0.
    """
    if cv1_open:
        return (n_tank * R * T * mdot_t - n_tank * A_a * ydot * Pa) / (A_a * y + V_a0 + V_t + V_t0)
    if cv2_open:
        return (n_tank * R * T * mdot_t + n_tank * A_b * ydot * Pb) / (A_b * (L - y) + V_b0 + V_t + V_t0)
    if pump_on:
        return n_tank * R * T * mdot_t / (V_t + V_t0)
    return 0.0


def tank_dpdt_prediction(mdot_t, cv1_open, cv2_open, pump_on, Pa, Pb, y, ydot,
                         n_tank, R, T, A_a, A_b, L, V_a0, V_b0, V_t, V_t0):
    """Scalar front door of :func:`tank_dpdt_prediction_nb` (same arguments, SI units)."""
    return float(tank_dpdt_prediction_nb(float(mdot_t), bool(cv1_open), bool(cv2_open),
                                         bool(pump_on), float(Pa), float(Pb), float(y),
                                         float(ydot), float(n_tank), float(R), float(T),
                                         float(A_a), float(A_b), float(L), float(V_a0),
                                         float(V_b0), float(V_t), float(V_t0)))


tank_mass_flow_nb = njit(cache=True)(tank_mass_flow)
tank_dpdt_plant_nb = njit(cache=True)(tank_dpdt_plant)
