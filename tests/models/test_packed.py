"""pack(): each parameter sits at the index named by its constant.

A non-default parameter set with a distinct value in every slot is used,
so a swapped index cannot go unnoticed (in the defaults T = T0 = T1 and
V_a0 = V_b0, which would hide a swap). Comparisons are exact: packing
copies floats, it does no arithmetic (except A_b = A_a - A_rod).
"""

from __future__ import annotations

import numpy as np

from pneumpc.models import packed as pk
from pneumpc.models.packed import pack
from pneumpc.params import DEFAULT_PARAMS, with_overrides

P = with_overrides(
    DEFAULT_PARAMS,
    {
        "gas.K": 1.39, "gas.R": 288.0, "gas.T": 300.0, "gas.T0": 290.0, "gas.T1": 295.0,
        "gas.P_atm": 100e3, "gas.rho0": 1.2, "gas.n_tank": 1.1,
        "geometry.A_a": 5e-4, "geometry.A_rod": 4e-5, "geometry.L": 0.13,
        "geometry.y_min": 0.001, "geometry.y_max": 0.119, "geometry.V_a0": 6e-6,
        "geometry.V_b0": 7e-6, "geometry.V_t": 2.1e-3, "geometry.V_t0": 1.1e-5,
        "geometry.M": 1.7,
        "valves.CV1.c_choked": 1.1e-9, "valves.CV1.c_unchoked": 1.0e-9,
        "valves.CV1.b": 0.31, "valves.CV1.power_W": 1.1,
        "valves.CV2.c_choked": 2.1e-9, "valves.CV2.c_unchoked": 2.0e-9,
        "valves.CV2.b": 0.32, "valves.CV2.power_W": 2.1,
        "valves.EV1.c_choked": 3.1e-9, "valves.EV1.c_unchoked": 3.0e-9,
        "valves.EV1.b": 0.33, "valves.EV1.power_W": 3.1,
        "valves.EV2.c_choked": 4.1e-9, "valves.EV2.c_unchoked": 4.0e-9,
        "valves.EV2.b": 0.34, "valves.EV2.power_W": 4.1,
        "valves.coil_decay": 0.7,
        "pumps.A.n_min": 10.0, "pumps.A.n_max": 4600.0, "pumps.A.P_min": 101e3,
        "pumps.A.P_max": 480e3, "pumps.A.p_min": 1.0, "pumps.A.p_max": 150.0,
        "pumps.A.speed_setpoint_rpm": 4200.0,
        "pumps.B.n_min": 20.0, "pumps.B.n_max": 4650.0, "pumps.B.P_min": 102e3,
        "pumps.B.P_max": 490e3, "pumps.B.p_min": 2.0, "pumps.B.p_max": 160.0,
        "pumps.B.speed_setpoint_rpm": 4250.0,
        "pumps.B.arx.a": [1.5, -0.6, 0.05], "pumps.B.arx.b": [0.1, 0.05], "pumps.B.arx.delay": 3,
        "friction.static": [1.0, 2.0, 3.0],
        "friction.dynamic_pos": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        "friction.dynamic_neg": [-1.0, -2.0, -3.0, -4.0, -5.0, -6.0],
        "timing.Ts": 0.005,
    },
)


def test_gas_slots():
    g, q = P.gas, pack(P).gas
    assert q.shape == (8,)
    assert (q[pk.G_K], q[pk.G_R], q[pk.G_T], q[pk.G_T0], q[pk.G_T1], q[pk.G_PATM],
            q[pk.G_RHO0], q[pk.G_NTANK]) == (g.K, g.R, g.T, g.T0, g.T1, g.P_atm, g.rho0, g.n_tank)


def test_geometry_slots():
    g, q = P.geometry, pack(P).geom
    assert q.shape == (11,)
    assert q[pk.GEO_AA] == g.A_a
    assert q[pk.GEO_AB] == g.A_b == 5e-4 - 4e-5
    assert q[pk.GEO_AROD] == g.A_rod
    assert q[pk.GEO_L] == g.L
    assert q[pk.GEO_YMIN] == g.y_min
    assert q[pk.GEO_YMAX] == g.y_max
    assert q[pk.GEO_VA0] == g.V_a0
    assert q[pk.GEO_VB0] == g.V_b0
    assert q[pk.GEO_VT] == g.V_t
    assert q[pk.GEO_VT0] == g.V_t0
    assert q[pk.GEO_M] == g.M


def test_valve_slots():
    q = pack(P)
    assert q.valves.shape == (4, 4)
    for row, name in ((pk.V_CV1, "CV1"), (pk.V_CV2, "CV2"), (pk.V_EV1, "EV1"), (pk.V_EV2, "EV2")):
        v = P.valves.by_name(name)
        assert q.valves[row, pk.VC_CC] == v.c_choked
        assert q.valves[row, pk.VC_CU] == v.c_unchoked
        assert q.valves[row, pk.VC_B] == v.b
        assert q.valves[row, pk.VC_POWER] == v.power_W
    assert q.coil_decay == 0.7


def test_pump_slots():
    q = pack(P)
    for idx, pp in ((pk.PUMP_A, P.pumps.A), (pk.PUMP_B, P.pumps.B)):
        b = q.pump_bounds[idx]
        assert (b[pk.PB_NMIN], b[pk.PB_NMAX], b[pk.PB_PMIN], b[pk.PB_PMAX],
                b[pk.PB_WMIN], b[pk.PB_WMAX], b[pk.PB_SET]) == (
            pp.n_min, pp.n_max, pp.P_min, pp.P_max, pp.p_min, pp.p_max, pp.speed_setpoint_rpm)
        assert tuple(q.pump_flow[idx]) == pp.flow_coeffs
        assert tuple(q.pump_power[idx]) == pp.power_coeffs
        assert q.arx_delay[idx] == pp.arx.delay
    # different ARX orders are zero padded to the longest
    assert q.arx_a.shape == (2, 3) and q.arx_b.shape == (2, 2)
    np.testing.assert_array_equal(q.arx_a[pk.PUMP_A], [1.7770, -0.7913, 0.0])
    np.testing.assert_array_equal(q.arx_b[pk.PUMP_A], [0.0143, 0.0])
    np.testing.assert_array_equal(q.arx_a[pk.PUMP_B], [1.5, -0.6, 0.05])
    np.testing.assert_array_equal(q.arx_b[pk.PUMP_B], [0.1, 0.05])
    assert q.arx_delay.dtype == np.int64
    np.testing.assert_array_equal(q.arx_delay, [2, 3])


def test_friction_and_timing_slots():
    q = pack(P)
    np.testing.assert_array_equal(q.fr_static, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(q.fr_pos, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    np.testing.assert_array_equal(q.fr_neg, [-1.0, -2.0, -3.0, -4.0, -5.0, -6.0])
    assert q.Ts == 0.005


def test_defaults_pack_and_dtypes():
    q = pack(DEFAULT_PARAMS)
    for arr in (q.gas, q.geom, q.valves, q.pump_flow, q.pump_power, q.pump_bounds,
                q.arx_a, q.arx_b, q.fr_static, q.fr_pos, q.fr_neg):
        assert arr.dtype == np.float64
    assert q.valves[pk.V_EV1, pk.VC_B] == 0.54
    assert q.pump_bounds[pk.PUMP_A, pk.PB_NMAX] == 4700.0
