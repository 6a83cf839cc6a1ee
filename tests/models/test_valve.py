"""Valve flow (SPEC 2.4) and coil power/energy (SPEC 2.5) against hand-worked values.

Hand values are written as the SPEC formula with the published numbers
(CV1 2.64e-9 / 2.34e-9 / b 0.50, ...; rho0 = 1.185 kg/m^3, T0 = T1 so
sqrt(T0/T1) = 1) and are never produced by the code under test.

Tolerance: ``rel=1e-12`` wherever the code evaluates the same closed form
in double precision; the only difference is the order of a handful of
multiplications, i.e. a few ulp (~1e-16 relative each).

Checks against the rounded numbers quoted in the comments (the hand
arithmetic) use the precision of the digits quoted, e.g. ``rel=1e-5`` for
six significant figures.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pneumpc.errors import PneumpcConfigError
from pneumpc.models import valve_energy, valve_mass_flow, valve_power_trace
from pneumpc.models.valve import coil_power_step, iso6358_flow
from pneumpc.params import DEFAULT_PARAMS, Gas, ValveParams, ValveSet

REL = 1e-12  # same closed form, different multiplication order: a few ulp
P_ATM = 101325.0  # Pa


# --------------------------------------------------------------------------
# hand-worked values, one per regime
# --------------------------------------------------------------------------


def test_cv1_choked():
    # r = 101325 / 400e3 = 0.2533 <= b = 0.50 -> choked
    # mdot = C_choked * p1 * rho0 * sqrt(T0/T1) = 2.64e-9 * 400e3 * 1.185 * 1
    #      = 1.056e-3 * 1.185 = 1.25136e-3 kg/s
    expected = 2.64e-9 * 400e3 * 1.185
    assert expected == pytest.approx(1.25136e-3, rel=1e-12)
    assert valve_mass_flow(400e3, P_ATM, "CV1") == pytest.approx(expected, rel=REL)


def test_cv1_unchoked():
    # r = 150e3 / 200e3 = 0.75 > b = 0.50 -> unchoked
    # x = (0.75 - 0.5) / (1 - 0.5) = 0.5 ; sqrt(1 - 0.25) = 0.8660254
    # mdot = 2.34e-9 * 200e3 * 1.185 * 0.8660254 = 5.5458e-4 * 0.8660254 = 4.80280e-4 kg/s
    expected = 2.34e-9 * 200e3 * 1.185 * math.sqrt(1.0 - ((0.75 - 0.5) / (1.0 - 0.5)) ** 2)
    assert expected == pytest.approx(4.80280e-4, rel=1e-5)
    assert valve_mass_flow(200e3, 150e3, "CV1") == pytest.approx(expected, rel=REL)


def test_cv2_unchoked_values():
    # CV2: r = 180e3 / 250e3 = 0.72; x = (0.72 - 0.5)/0.5 = 0.44; 1 - x^2 = 0.8064
    # mdot = 2.57e-9 * 250e3 * 1.185 * sqrt(0.8064) = 7.613625e-4 * 0.898 = 6.83705e-4 kg/s
    expected = 2.57e-9 * 250e3 * 1.185 * math.sqrt(1.0 - 0.44**2)
    assert expected == pytest.approx(6.83705e-4, rel=1e-5)
    assert valve_mass_flow(250e3, 180e3, "CV2") == pytest.approx(expected, rel=REL)


def test_reverse_flow_is_negative_with_roles_swapped():
    # p_down = 200 kPa > p_up = 150 kPa: flow goes from the chamber back to the supply.
    # Swap roles: p1 = 200e3, p2 = 150e3, the CV1 unchoked value above with a minus sign.
    expected = -2.34e-9 * 200e3 * 1.185 * math.sqrt(1.0 - 0.5**2)
    assert valve_mass_flow(150e3, 200e3, "CV1") == pytest.approx(expected, rel=REL)
    # choked reverse: p1 = 400e3, p2 = 101325, r = 0.2533 <= 0.5
    assert valve_mass_flow(P_ATM, 400e3, "CV1") == pytest.approx(-2.64e-9 * 400e3 * 1.185, rel=REL)


def test_ev1_exhaust_to_atmosphere_choked():
    # EV1, chamber A at 300 kPa to P_atm: r = 101325/300e3 = 0.33775 <= b = 0.54 -> choked
    # mdot = 3.35e-9 * 300e3 * 1.185 = 1.005e-3 * 1.185 = 1.190925e-3 kg/s
    expected = 3.35e-9 * 300e3 * 1.185
    assert expected == pytest.approx(1.190925e-3, rel=1e-12)
    assert valve_mass_flow(300e3, P_ATM, "EV1") == pytest.approx(expected, rel=REL)


def test_ev2_exhaust_to_atmosphere_unchoked():
    # EV2, chamber B at 150 kPa to P_atm: r = 101325/150e3 = 0.6755 > b = 0.52 -> unchoked
    # x = (0.6755 - 0.52) / (1 - 0.52) = 0.1555 / 0.48 = 0.323958
    # mdot = 1.77e-9 * 150e3 * 1.185 * sqrt(1 - 0.323958^2) = 3.146175e-4 * 0.946071 = 2.97651e-4 kg/s
    r = 101325.0 / 150e3
    expected = 1.77e-9 * 150e3 * 1.185 * math.sqrt(1.0 - ((r - 0.52) / (1.0 - 0.52)) ** 2)
    assert expected == pytest.approx(2.97651e-4, rel=1e-5)
    assert valve_mass_flow(150e3, P_ATM, "EV2") == pytest.approx(expected, rel=REL)


def test_exactly_at_critical_ratio_is_choked_and_jump_is_kept():
    # r = 100e3 / 200e3 = 0.5 = b: SPEC's "r <= b" is the choked branch
    # mdot = 2.64e-9 * 200e3 * 1.185 = 6.2568e-4 kg/s
    assert valve_mass_flow(200e3, 100e3, "CV1") == pytest.approx(2.64e-9 * 200e3 * 1.185, rel=REL)
    # just above b the unchoked conductance applies: sqrt(1 - ~0) = 1, so the flow
    # drops to C_unchoked/C_choked = 2.34/2.64 of it (the published jump, decisions D-F5)
    above = valve_mass_flow(200e3, 100e3 * (1 + 1e-12), "CV1")
    assert above == pytest.approx(2.34e-9 * 200e3 * 1.185, rel=1e-9)  # x ~ 2e-12, sqrt(1-x^2) = 1 - 2e-24


def test_upstream_temperature_factor():
    # T1 = 313.15 K: factor sqrt(T0/T1) = sqrt(293.15/313.15) = 0.967537
    gas = Gas(T1=313.15)
    expected = 2.64e-9 * 400e3 * 1.185 * math.sqrt(293.15 / 313.15)
    assert valve_mass_flow(400e3, P_ATM, "CV1", gas=gas) == pytest.approx(expected, rel=REL)


def test_valve_parameter_object_and_custom_set():
    v = ValveParams(c_choked=1e-9, c_unchoked=5e-10, b=0.3, power_W=1.0)
    # r = 0.25 <= 0.3 choked: 1e-9 * 400e3 * 1.185 = 4.74e-4
    assert valve_mass_flow(400e3, 100e3, v) == pytest.approx(1e-9 * 400e3 * 1.185, rel=REL)
    vs = ValveSet(CV1=v)
    assert valve_mass_flow(400e3, 100e3, "cv1", valves=vs) == pytest.approx(4.74e-4, rel=REL)


def test_unknown_valve_is_a_config_error():
    with pytest.raises(PneumpcConfigError, match="EV3"):
        valve_mass_flow(2e5, 1e5, "EV3")
    with pytest.raises(PneumpcConfigError, match="valve"):
        valve_mass_flow(2e5, 1e5, 3)


def test_kernel_nonpositive_pressure_gives_zero():
    # decisions D-F7: only a diverged integrator gives p <= 0; the model stays finite
    assert iso6358_flow(0.0, 0.0, 2.64e-9, 2.34e-9, 0.5, 1.185, 293.15, 293.15) == 0.0
    assert iso6358_flow(-1.0, -2.0, 2.64e-9, 2.34e-9, 0.5, 1.185, 293.15, 293.15) == 0.0


# --------------------------------------------------------------------------
# properties
# --------------------------------------------------------------------------

pressures = st.floats(min_value=1e3, max_value=1e6, allow_nan=False)
valve_names = st.sampled_from(["CV1", "CV2", "EV1", "EV2"])


@settings(max_examples=200, deadline=None)
@given(p=pressures, name=valve_names)
def test_zero_flow_at_equal_pressures(p, name):
    # r = 1 -> x = 1 -> sqrt(1 - 1) = 0 exactly ([resolved] ISO 6358 form)
    assert valve_mass_flow(p, p, name) == 0.0


@settings(max_examples=200, deadline=None)
@given(p1=pressures, p2=pressures, name=valve_names)
def test_sign_and_antisymmetry(p1, p2, name):
    f = valve_mass_flow(p1, p2, name)
    g = valve_mass_flow(p2, p1, name)
    # same formula on swapped arguments with a sign flip: exactly antisymmetric (D-F4)
    assert f == -g
    if p1 >= p2:
        assert f >= 0.0
    else:
        assert f <= 0.0


@settings(max_examples=200, deadline=None)
@given(p_down=pressures, lo=pressures, hi=pressures, name=valve_names)
def test_non_decreasing_in_p_up(p_down, lo, hi, name):
    lo, hi = sorted((lo, hi))
    f_lo = valve_mass_flow(lo, p_down, name)
    f_hi = valve_mass_flow(hi, p_down, name)
    # exact comparison could fail only by rounding when lo ~ hi; allow 1e-12 relative
    assert f_hi >= f_lo - 1e-12 * abs(f_lo)


def test_scalar_list_array_identical_and_broadcast():
    p_up = [400e3, 200e3, 150e3, 101325.0]
    p_dn = [101325.0, 150e3, 200e3, 101325.0]
    arr = valve_mass_flow(np.array(p_up), np.array(p_dn), "CV1")
    lst = valve_mass_flow(p_up, p_dn, "CV1")
    sc = [valve_mass_flow(a, b, "CV1") for a, b in zip(p_up, p_dn)]
    assert isinstance(sc[0], float)
    np.testing.assert_array_equal(arr, lst)
    np.testing.assert_array_equal(arr, np.array(sc))
    # (3, 1) x (4,) -> (3, 4), each element equal to the scalar call
    up = np.array([[300e3], [200e3], [120e3]])
    dn = np.array([101325.0, 150e3, 250e3, 300e3])
    out = valve_mass_flow(up, dn, "EV1")
    assert out.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            assert out[i, j] == valve_mass_flow(float(up[i, 0]), float(dn[j]), "EV1")
    # a scalar against an array broadcasts too
    assert valve_mass_flow(300e3, dn, "EV2").shape == (4,)


# --------------------------------------------------------------------------
# coil power and energy (SPEC 2.5)
# --------------------------------------------------------------------------

P_SS = (2.88, 4.56, 2.88, 2.64)  # W, CV1 CV2 EV1 EV2 (SPEC 2.5)


def _hand_trace(commands, p0=(0.0, 0.0, 0.0, 0.0)):
    """Plain loop of SPEC 2.5: p[k] = 0.72 p[k-1] + 0.28 P u[k]."""
    out = []
    prev = list(p0)
    for row in commands:
        prev = [0.72 * prev[i] + 0.28 * P_SS[i] * row[i] for i in range(4)]
        out.append(prev)
    return np.array(out)


def test_coil_power_step_by_hand():
    # from rest, on: 0.72 * 0 + 0.28 * 2.88 * 1 = 0.8064 W ; next: 0.72*0.8064 + 0.8064 = 1.386 W
    p1 = coil_power_step(0.0, 1.0, 2.88, 0.72)
    assert p1 == pytest.approx(0.8064, rel=REL)
    assert coil_power_step(p1, 1.0, 2.88, 0.72) == pytest.approx(0.72 * 0.8064 + 0.8064, rel=REL)
    # off: pure decay 0.72 * 2.0 = 1.44 W
    assert coil_power_step(2.0, 0.0, 4.56, 0.72) == pytest.approx(1.44, rel=REL)


def test_valve_power_trace_against_hand_loop():
    rng = np.random.default_rng(7)
    modes_valves = np.eye(5, 4, k=-1)  # rows M1..M5 of SPEC 1.1 (M1 all zero)
    commands = modes_valves[rng.integers(0, 5, size=60)]
    got = valve_power_trace(commands)
    # lfilter vs a Python loop: 60 recursions of one multiply-add, rounding ~1e-15 W
    np.testing.assert_allclose(got, _hand_trace(commands), rtol=0, atol=1e-12)
    # with a non-zero initial coil state
    p0 = (1.0, 0.5, 2.0, 0.1)
    np.testing.assert_allclose(
        valve_power_trace(commands, p0=p0), _hand_trace(commands, p0), rtol=0, atol=1e-12
    )


def test_valve_power_trace_settles_at_steady_power():
    got = valve_power_trace(np.ones((200, 4)))
    # 0.72^200 ~ 3e-29: the filter has unit DC gain (decisions D-F8)
    np.testing.assert_allclose(got[-1], P_SS, rtol=1e-12)


def test_valve_power_trace_shape_error():
    with pytest.raises(PneumpcConfigError, match=r"\(N, 4\)"):
        valve_power_trace(np.ones((5, 3)))


def test_valve_energy_by_hand():
    powers = np.array([[2.88, 0.0, 0.0, 2.64], [0.8064, 1.2768, 0.5, 0.0]])
    # row 0: (2.88 + 0 + 0 + 2.64) * 0.01 = 0.0552 J ; row 1: (0.8064+1.2768+0.5)*0.01 = 0.025832 J
    np.testing.assert_allclose(valve_energy(powers, 0.01), [0.0552, 0.025832], rtol=1e-12)
    # charge valves only: row 0: 2.88 * 0.01 = 0.0288 J ; row 1: (0.8064 + 1.2768) * 0.01 = 0.020832 J
    np.testing.assert_allclose(
        valve_energy(powers, 0.01, charge_only=True), [0.0288, 0.020832], rtol=1e-12
    )
    # one sample as a 1-d vector gives a scalar: (2.88 + 4.56 + 2.88 + 2.64) * 0.01 = 0.1296 J
    assert float(valve_energy([2.88, 4.56, 2.88, 2.64], 0.01)) == pytest.approx(0.1296, rel=1e-12)


def test_default_set_matches_spec_table():
    vs = DEFAULT_PARAMS.valves
    table = {
        "CV1": (2.64e-9, 2.34e-9, 0.50, 2.88),
        "CV2": (2.87e-9, 2.57e-9, 0.50, 4.56),
        "EV1": (3.35e-9, 2.00e-9, 0.54, 2.88),
        "EV2": (2.93e-9, 1.77e-9, 0.52, 2.64),
    }
    for name, (cc, cu, b, pw) in table.items():
        v = vs.by_name(name)
        assert (v.c_choked, v.c_unchoked, v.b, v.power_W) == (cc, cu, b, pw)
        # D-F5 monotonicity relies on C_choked > C_unchoked for every valve
        assert v.c_choked > v.c_unchoked
    assert vs.coil_decay == 0.72
