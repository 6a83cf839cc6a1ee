"""Chamber volumes, pressure dynamics, pneumatic force and Newton (SPEC 2.1, 2.2).

Hand values use the published/assumed defaults as literals: K = 1.4,
R = 287, T = 293.15 K, A_a = pi 0.012^2, A_rod = pi 0.003175^2, L = 0.127 m,
V_a0 = V_b0 = 5e-6 m^3, P_atm = 101325 Pa.

Tolerance ``rel=1e-12``: same closed forms, different operation order.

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

from pneumpc.models import acceleration, dpa_dt, dpb_dt, pneumatic_force, volume_a, volume_b
from pneumpc.models.cylinder import dpa_dt_nb, dpb_dt_nb, pneumatic_force_nb
from pneumpc.params import DEFAULT_PARAMS

REL = 1e-12
K, R, T = 1.4, 287.0, 293.15
A_A = math.pi * 0.012**2  # 4.5239e-4 m^2
A_ROD = math.pi * 0.003175**2  # 3.1669e-5 m^2
A_B = A_A - A_ROD  # 4.2072e-4 m^2
L, V0, P_ATM = 0.127, 5e-6, 101325.0


def test_areas_match_defaults():
    g = DEFAULT_PARAMS.geometry
    assert A_A == pytest.approx(4.524e-4, rel=1e-3)  # SPEC quotes 4 digits
    assert A_ROD == pytest.approx(3.167e-5, rel=1e-3)
    assert g.A_a == pytest.approx(A_A, rel=REL)
    assert g.A_rod == pytest.approx(A_ROD, rel=REL)
    assert g.A_b == pytest.approx(A_B, rel=REL)


def test_volumes_by_hand():
    # V_a(0.05) = 4.5239e-4 * 0.05 + 5e-6 = 2.26195e-5 + 5e-6 = 2.76195e-5 m^3
    assert volume_a(0.05, A_A, V0) == pytest.approx(2.76195e-5, rel=1e-5)
    # V_b(0.05) = 4.2072e-4 * (0.127 - 0.05) + 5e-6 = 3.23956e-5 + 5e-6 = 3.73956e-5 m^3
    assert volume_b(0.05, A_B, L, V0) == pytest.approx(A_B * 0.077 + 5e-6, rel=REL)
    assert volume_b(0.05, A_B, L, V0) == pytest.approx(3.73956e-5, rel=1e-5)
    # at the hard stops: V_a(0) = V_a0 ; V_b(0.12) = A_b * 0.007 + V_b0 > 0 (L > 0.12)
    assert volume_a(0.0, A_A, V0) == V0
    assert volume_b(0.12, A_B, L, V0) == pytest.approx(A_B * 0.007 + V0, rel=REL)


def test_dpa_dt_at_rest_charging():
    # ydot = 0, mdot_a = 1e-4 kg/s, y = 0.05:
    # dPa/dt = 1.4 * 287 * 293.15 * 1e-4 / 2.76195e-5 = 11.77879 / 2.76195e-5 = 4.26468e5 Pa/s
    expected = 1.4 * 287.0 * 293.15 * 1e-4 / (A_A * 0.05 + 5e-6)
    assert expected == pytest.approx(4.26468e5, rel=1e-5)
    assert dpa_dt(200e3, 0.05, 0.0, 1e-4, K, R, T, A_A, V0) == pytest.approx(expected, rel=REL)


def test_dpa_dt_moving_piston():
    # extending at 0.1 m/s with Pa = 200 kPa and mdot_a = 1e-4 kg/s:
    # piston term 1.4 * 4.5239e-4 * 0.1 * 200e3 = 12.66690 ; (11.77879 - 12.66690) / 2.76195e-5
    # = -0.88811 / 2.76195e-5 = -3.21555e4 Pa/s  (expansion outruns the inflow)
    expected = (1.4 * 287.0 * 293.15 * 1e-4 - 1.4 * A_A * 0.1 * 200e3) / (A_A * 0.05 + 5e-6)
    assert expected == pytest.approx(-3.21555e4, rel=1e-4)
    assert dpa_dt(200e3, 0.05, 0.1, 1e-4, K, R, T, A_A, V0) == pytest.approx(expected, rel=REL)
    # closed chamber (mdot = 0), retracting (ydot < 0): compression raises Pa
    assert dpa_dt(150e3, 0.05, -0.1, 0.0, K, R, T, A_A, V0) > 0


def test_dpb_dt_at_rest_and_moving():
    # at rest, mdot_b = -5e-5 kg/s (exhausting), y = 0.05:
    # 1.4 * 287 * 293.15 * (-5e-5) / 3.739545e-5 = -5.889383 / 3.739545e-5 = -1.57489e5 Pa/s
    rest = 1.4 * 287.0 * 293.15 * (-5e-5) / (A_B * (0.127 - 0.05) + 5e-6)
    assert rest == pytest.approx(-1.57489e5, rel=1e-5)
    assert dpb_dt(180e3, 0.05, 0.0, -5e-5, K, R, T, A_B, L, V0) == pytest.approx(rest, rel=REL)
    # extending (ydot = +0.2 m/s) compresses B: + 1.4 * A_b * 0.2 * 180e3 = +21.204294 in the numerator
    moving = (1.4 * 287.0 * 293.15 * (-5e-5) + 1.4 * A_B * 0.2 * 180e3) / (A_B * 0.077 + 5e-6)
    assert moving == pytest.approx((-5.889383 + 21.204294) / 3.739545e-5, rel=1e-6)  # 7-digit literals
    assert dpb_dt(180e3, 0.05, 0.2, -5e-5, K, R, T, A_B, L, V0) == pytest.approx(moving, rel=REL)


def test_pneumatic_force_by_hand():
    # Pa = 300 kPa, Pb = 200 kPa:
    # 300e3 * 4.52389e-4 - 200e3 * 4.20720e-4 - 101325 * 3.16692e-5
    # = 135.717 - 84.144 - 3.209 = 48.364 N
    expected = 300e3 * A_A - 200e3 * A_B - 101325.0 * A_ROD
    assert expected == pytest.approx(48.364, rel=1e-4)
    assert pneumatic_force(300e3, 200e3, A_A, A_B, P_ATM) == pytest.approx(expected, rel=REL)
    # both chambers at atmosphere: no force at all (the rod's atmosphere term balances)
    assert pneumatic_force(P_ATM, P_ATM, A_A, A_B, P_ATM) == pytest.approx(0.0, abs=1e-12)
    # SPEC 2.7 remark: 10 kPa over atmosphere in A alone -> 1e4 * A_a = 4.524 N
    assert pneumatic_force(P_ATM + 1e4, P_ATM, A_A, A_B, P_ATM) == pytest.approx(1e4 * A_A, rel=1e-9)


def test_acceleration_by_hand():
    # (48.364 - 4.8606) / 1.0 kg = 43.503 m/s^2 ; with M = 2 kg half of it
    assert acceleration(48.364, 4.8606, 1.0) == pytest.approx(43.5034, rel=REL)
    assert acceleration(48.364, 4.8606, 2.0) == pytest.approx(21.7517, rel=REL)


def test_compiled_twins_equal_python():
    args = (200e3, 0.05, 0.1, 1e-4, K, R, T, A_A, V0)
    assert dpa_dt_nb(*args) == dpa_dt(*args)
    args = (180e3, 0.05, 0.2, -5e-5, K, R, T, A_B, L, V0)
    assert dpb_dt_nb(*args) == dpb_dt(*args)
    assert pneumatic_force_nb(3e5, 2e5, A_A, A_B, P_ATM) == pneumatic_force(3e5, 2e5, A_A, A_B, P_ATM)


def test_arrays_and_lists_broadcast():
    y = np.array([0.0, 0.05, 0.12])
    pa = np.array([[150e3], [250e3]])
    out = dpa_dt(pa, y, 0.1, 1e-4, K, R, T, A_A, V0)
    assert out.shape == (2, 3)
    assert out[1, 1] == dpa_dt(250e3, 0.05, 0.1, 1e-4, K, R, T, A_A, V0)
    f = pneumatic_force(np.array([3e5, 2e5]), np.array([2e5, 2e5]), A_A, A_B, P_ATM)
    np.testing.assert_array_equal(f, [pneumatic_force(3e5, 2e5, A_A, A_B, P_ATM),
                                      pneumatic_force(2e5, 2e5, A_A, A_B, P_ATM)])


# --------------------------------------------------------------------------
# physical oracles
# --------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(P=st.floats(5e4, 6e5), y=st.floats(0.0, 0.12), v=st.floats(-1.5, 1.5))
def test_closed_chambers_are_adiabatic(P, y, v):
    # mdot = 0: d(P V^K)/dt = V^(K-1) (V dP/dt + K P dV/dt) = 0, with dV_a/dt = A_a v
    # and dV_b/dt = -A_b v. Relative 1e-12 of the largest term: two products that cancel.
    va = A_A * y + V0
    lhs = va * dpa_dt(P, y, v, 0.0, K, R, T, A_A, V0) + K * P * A_A * v
    assert abs(lhs) <= 1e-12 * (K * P * A_A * abs(v) + 1e-30)
    vb = A_B * (L - y) + V0
    lhs = vb * dpb_dt(P, y, v, 0.0, K, R, T, A_B, L, V0) - K * P * A_B * v
    assert abs(lhs) <= 1e-12 * (K * P * A_B * abs(v) + 1e-30)


@settings(max_examples=200, deadline=None)
@given(P=st.floats(5e4, 6e5), y=st.floats(0.0, 0.12), m=st.floats(-1e-3, 1e-3))
def test_piston_at_rest_mass_balance(P, y, m):
    # v = 0: V dP/dt / (K R T) is the mass inflow (adiabatic filling of a fixed volume)
    va = A_A * y + V0
    assert va * dpa_dt(P, y, 0.0, m, K, R, T, A_A, V0) / (K * R * T) == pytest.approx(m, rel=1e-12, abs=1e-300)
    vb = A_B * (L - y) + V0
    assert vb * dpb_dt(P, y, 0.0, m, K, R, T, A_B, L, V0) / (K * R * T) == pytest.approx(m, rel=1e-12, abs=1e-300)
