"""VC tank: net inflow and both derivative forms of SPEC 2.3 against hand values.

Both forms use the tank polytropic index n_tank in place of K (decisions
D-F2); the default is n_tank = 1.0 (isothermal, docs/assumptions.md A4).
Literals: R = 287, T = 293.15 K, V_t = 2.0e-3, V_t0 = 1e-5 m^3,
A_a = pi 0.012^2, A_b = A_a - pi 0.003175^2, L = 0.127, V_a0 = V_b0 = 5e-6.

Tolerance ``rel=1e-12``: same closed form, different operation order.
Comparisons with rounded numbers quoted in comments use the digits quoted.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneumpc.models import tank_dpdt_plant, tank_dpdt_prediction, tank_mass_flow
from pneumpc.models.tank import tank_dpdt_plant_nb, tank_dpdt_prediction_nb, tank_mass_flow_nb
from pneumpc.params import DEFAULT_PARAMS

REL = 1e-12
R, T, VT, VT0 = 287.0, 293.15, 2.0e-3, 1e-5
A_A = math.pi * 0.012**2
A_B = A_A - math.pi * 0.003175**2
L, VA0, VB0 = 0.127, 5e-6, 5e-6


def _pred(mdot_t, cv1, cv2, pump, Pa=250e3, Pb=150e3, y=0.05, ydot=0.1, n=1.0):
    return tank_dpdt_prediction(mdot_t, cv1, cv2, pump, Pa, Pb, y, ydot,
                                n, R, T, A_A, A_B, L, VA0, VB0, VT, VT0)


def test_default_index_is_isothermal():
    assert DEFAULT_PARAMS.gas.n_tank == 1.0


def test_tank_mass_flow_by_hand():
    # S_p = 1, pump 3.8e-4, m1 (CV2) = 1e-4, m3 (CV1) = 2e-4: 3.8e-4 - 3e-4 = 8e-5 kg/s
    assert tank_mass_flow(1, 3.8e-4, 1e-4, 2e-4) == pytest.approx(8e-5, rel=REL)
    # pump off: -(m3 + m1)
    assert tank_mass_flow(0, 3.8e-4, 1e-4, 2e-4) == pytest.approx(-3e-4, rel=REL)
    assert tank_mass_flow_nb(1.0, 3.8e-4, 1e-4, 2e-4) == tank_mass_flow(1.0, 3.8e-4, 1e-4, 2e-4)
    np.testing.assert_allclose(tank_mass_flow(np.array([0, 1]), 3.8e-4, 0.0, 0.0), [0.0, 3.8e-4])


def test_plant_form_by_hand():
    # n R T mdot / (V_t + V_t0) = 1.0 * 287 * 293.15 * 3.8e-4 / 2.01e-3 = 31.970939 / 2.01e-3
    #   = 15905.94 Pa/s (pump A alone at ~4300 RPM into 101 kPa: ~16 kPa/s)
    expected = 1.0 * 287.0 * 293.15 * 3.8e-4 / (2.0e-3 + 1e-5)
    assert expected == pytest.approx(15905.94, rel=1e-6)
    assert tank_dpdt_plant(3.8e-4, 1.0, R, T, VT, VT0) == pytest.approx(expected, rel=REL)
    # adiabatic variant: 1.4 times as fast
    assert tank_dpdt_plant(3.8e-4, 1.4, R, T, VT, VT0) == pytest.approx(1.4 * expected, rel=REL)
    assert tank_dpdt_plant_nb(3.8e-4, 1.0, R, T, VT, VT0) == tank_dpdt_plant(3.8e-4, 1.0, R, T, VT, VT0)
    out = tank_dpdt_plant(np.array([0.0, -1e-4, 3.8e-4]), 1.0, R, T, VT, VT0)
    assert out.shape == (3,) and out[0] == 0.0 and out[1] < 0.0


def test_prediction_w1_cv1_open():
    # lumped with chamber A: (n R T mdot_t - n A_a ydot Pa) / (A_a y + V_a0 + V_t + V_t0)
    # = (287 * 293.15 * (-2e-4) - 4.5239e-4 * 0.1 * 250e3) / (2.26195e-5 + 5e-6 + 2.01e-3)
    # = (-16.82681 - 11.30973) / 2.037620e-3 = -13808.5 Pa/s
    expected = (1.0 * 287.0 * 293.15 * (-2e-4) - 1.0 * A_A * 0.1 * 250e3) / (
        A_A * 0.05 + 5e-6 + 2.0e-3 + 1e-5
    )
    assert expected == pytest.approx(-13808.5, rel=1e-5)
    assert _pred(-2e-4, True, False, False) == pytest.approx(expected, rel=REL)
    # the pump flag does not change the lumped case (pump flow is inside mdot_t)
    assert _pred(-2e-4, True, False, True) == pytest.approx(expected, rel=REL)


def test_prediction_w2_cv2_open():
    # lumped with chamber B: (n R T mdot_t + n A_b ydot Pb) / (A_b (L - y) + V_b0 + V_t + V_t0)
    # = (-8.413405 + 4.20720e-4 * 0.1 * 150e3) / (3.23954e-5 + 5e-6 + 2.01e-3)
    # = (-8.413405 + 6.310802) / 2.047395e-3 = -1026.97 Pa/s
    expected = (1.0 * 287.0 * 293.15 * (-1e-4) + 1.0 * A_B * 0.1 * 150e3) / (
        A_B * (0.127 - 0.05) + 5e-6 + 2.0e-3 + 1e-5
    )
    assert expected == pytest.approx(-1026.97, rel=1e-5)
    assert _pred(-1e-4, False, True, False) == pytest.approx(expected, rel=REL)


def test_prediction_w3_pump_only():
    # no CV open, pump on: n R T mdot_t / (V_t + V_t0) = the plant form
    expected = 1.0 * 287.0 * 293.15 * 3.8e-4 / 2.01e-3
    assert _pred(3.8e-4, False, False, True) == pytest.approx(expected, rel=REL)
    assert _pred(3.8e-4, False, False, True) == pytest.approx(
        tank_dpdt_plant(3.8e-4, 1.0, R, T, VT, VT0), rel=REL
    )


def test_prediction_w0_nothing():
    # no CV open, pump off: exactly 0 whatever mdot_t says
    assert _pred(0.0, False, False, False) == 0.0
    assert _pred(1e-3, False, False, False) == 0.0


def test_prediction_cv1_checked_before_cv2():
    # decisions D-F3: no mode opens both, but the function is total; CV1 wins
    assert _pred(-2e-4, True, True, False) == _pred(-2e-4, True, False, False)


def test_prediction_uses_n_tank():
    # adiabatic (n = 1.4) W=1: every term scales by 1.4
    assert _pred(-2e-4, True, False, False, n=1.4) == pytest.approx(
        1.4 * _pred(-2e-4, True, False, False), rel=REL
    )


def test_prediction_compiled_kernel_agrees():
    args = (-2e-4, True, False, False, 250e3, 150e3, 0.05, 0.1,
            1.0, R, T, A_A, A_B, L, VA0, VB0, VT, VT0)
    assert tank_dpdt_prediction_nb(*args) == tank_dpdt_prediction(*args)
