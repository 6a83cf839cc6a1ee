"""Parameters packed into flat float arrays for compiled (numba) code.

Compiled kernels cannot take dataclasses, so the plant and the
controllers receive a :class:`Packed` tuple of arrays. The index constants
below are the single map from a parameter to its slot; use them, never
bare numbers.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pneumpc.params import VALVE_NAMES, SystemParams

# gas: K, R, T, T0, T1, P_atm, rho0, n_tank
G_K, G_R, G_T, G_T0, G_T1, G_PATM, G_RHO0, G_NTANK = range(8)
# geometry: A_a, A_b, A_rod, L, y_min, y_max, V_a0, V_b0, V_t, V_t0, M
(GEO_AA, GEO_AB, GEO_AROD, GEO_L, GEO_YMIN, GEO_YMAX,
 GEO_VA0, GEO_VB0, GEO_VT, GEO_VT0, GEO_M) = range(11)
# valves: rows CV1, CV2, EV1, EV2; columns c_choked, c_unchoked, b, power_W
V_CV1, V_CV2, V_EV1, V_EV2 = range(4)
VC_CC, VC_CU, VC_B, VC_POWER = range(4)
# pump bounds: n_min, n_max, P_min, P_max, p_min, p_max, speed_setpoint
PB_NMIN, PB_NMAX, PB_PMIN, PB_PMAX, PB_WMIN, PB_WMAX, PB_SET = range(7)
PUMP_A, PUMP_B = 0, 1


class Packed(NamedTuple):
    """Flat-array view of :class:`~pneumpc.params.SystemParams` (all SI)."""

    gas: np.ndarray          # (8,)
    geom: np.ndarray         # (11,)
    valves: np.ndarray       # (4, 4)
    coil_decay: float
    pump_flow: np.ndarray    # (2, 9)
    pump_power: np.ndarray   # (2, 9)
    pump_bounds: np.ndarray  # (2, 7)
    arx_a: np.ndarray        # (2, na_max), zero padded
    arx_b: np.ndarray        # (2, nb_max), zero padded
    arx_delay: np.ndarray    # (2,) int64
    fr_static: np.ndarray    # (3,)
    fr_pos: np.ndarray       # (6,)
    fr_neg: np.ndarray       # (6,)
    Ts: float


def pack(p: SystemParams) -> Packed:
    """Pack ``p`` for compiled code (see the index constants of this module)."""
    g, geo = p.gas, p.geometry
    gas = np.array([g.K, g.R, g.T, g.T0, g.T1, g.P_atm, g.rho0, g.n_tank], dtype=np.float64)
    geom = np.array(
        [geo.A_a, geo.A_b, geo.A_rod, geo.L, geo.y_min, geo.y_max,
         geo.V_a0, geo.V_b0, geo.V_t, geo.V_t0, geo.M], dtype=np.float64,
    )
    valves = np.array(
        [[v.c_choked, v.c_unchoked, v.b, v.power_W]
         for v in (p.valves.by_name(n) for n in VALVE_NAMES)], dtype=np.float64,
    )
    pumps = (p.pumps.A, p.pumps.B)
    na = max(len(q.arx.a) for q in pumps)
    nb = max(len(q.arx.b) for q in pumps)
    arx_a = np.zeros((2, na))
    arx_b = np.zeros((2, nb))
    for i, q in enumerate(pumps):
        arx_a[i, : len(q.arx.a)] = q.arx.a
        arx_b[i, : len(q.arx.b)] = q.arx.b
    return Packed(
        gas=gas,
        geom=geom,
        valves=valves,
        coil_decay=float(p.valves.coil_decay),
        pump_flow=np.array([q.flow_coeffs for q in pumps], dtype=np.float64),
        pump_power=np.array([q.power_coeffs for q in pumps], dtype=np.float64),
        pump_bounds=np.array(
            [[q.n_min, q.n_max, q.P_min, q.P_max, q.p_min, q.p_max, q.speed_setpoint_rpm]
             for q in pumps], dtype=np.float64,
        ),
        arx_a=arx_a,
        arx_b=arx_b,
        arx_delay=np.array([q.arx.delay for q in pumps], dtype=np.int64),
        fr_static=np.array(p.friction.static, dtype=np.float64),
        fr_pos=np.array(p.friction.dynamic_pos, dtype=np.float64),
        fr_neg=np.array(p.friction.dynamic_neg, dtype=np.float64),
        Ts=float(p.timing.Ts),
    )
