"""Cylinder: chamber volumes, pressure dynamics, force and motion (SPEC 2.1, 2.2).

These formulas have no branches, so each is written once as plain
arithmetic that works on NumPy arrays; the ``*_nb`` twins are the same
Python functions compiled by numba for the plant and prediction loops.
"""

from __future__ import annotations

from numba import njit

__all__ = [
    "volume_a", "volume_b", "dpa_dt", "dpb_dt", "pneumatic_force", "acceleration",
    "volume_a_nb", "volume_b_nb", "dpa_dt_nb", "dpb_dt_nb", "pneumatic_force_nb",
    "acceleration_nb",
]


def volume_a(y, A_a, V_a0):
    """Chamber A volume ``V_a = A_a y + V_a0`` [m^3] (SPEC 2.1); y [m], A_a [m^2], V_a0 [m^3]."""
    return A_a * y + V_a0


def volume_b(y, A_b, L, V_b0):
    """Chamber B volume ``V_b = A_b (L - y) + V_b0`` [m^3] (SPEC 2.1); y, L [m], A_b [m^2]."""
    return A_b * (L - y) + V_b0


def dpa_dt(Pa, y, ydot, mdot_a, K, R, T, A_a, V_a0):
    """Chamber A pressure derivative [Pa/s] (SPEC 2.2).

    ``dPa/dt = (K R T mdot_a - K A_a ydot Pa) / (A_a y + V_a0)``

    Parameters: Pa [Pa], y [m], ydot [m/s], mdot_a net inflow [kg/s],
    K [-], R [J/(kg K)], T [K], A_a [m^2], V_a0 [m^3].
    """
    return (K * R * T * mdot_a - K * A_a * ydot * Pa) / (A_a * y + V_a0)


def dpb_dt(Pb, y, ydot, mdot_b, K, R, T, A_b, L, V_b0):
    """Chamber B pressure derivative [Pa/s] (SPEC 2.2).

    ``dPb/dt = (K R T mdot_b + K A_b ydot Pb) / (A_b (L - y) + V_b0)``

    Parameters: Pb [Pa], y [m], ydot [m/s], mdot_b net inflow [kg/s],
    K [-], R [J/(kg K)], T [K], A_b [m^2], L [m], V_b0 [m^3].
    """
    return (K * R * T * mdot_b + K * A_b * ydot * Pb) / (A_b * (L - y) + V_b0)


def pneumatic_force(Pa, Pb, A_a, A_b, P_atm):
    """Pneumatic force ``F_p = Pa A_a - Pb A_b - P_atm (A_a - A_b)`` [N] (SPEC 2.2).

    Pressures absolute [Pa], areas [m^2]; positive pushes toward +y.
    """
    return Pa * A_a - Pb * A_b - P_atm * (A_a - A_b)


def acceleration(F_p, F_f, M):
    """Carriage acceleration ``yddot = (F_p - F_f) / M`` [m/s^2] (SPEC 2.2); forces [N], M [kg]."""
    return (F_p - F_f) / M


volume_a_nb = njit(cache=True)(volume_a)
volume_b_nb = njit(cache=True)(volume_b)
dpa_dt_nb = njit(cache=True)(dpa_dt)
dpb_dt_nb = njit(cache=True)(dpb_dt)
pneumatic_force_nb = njit(cache=True)(pneumatic_force)
acceleration_nb = njit(cache=True)(acceleration)
