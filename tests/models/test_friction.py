"""Friction fits and the prediction's stick-slip rule (SPEC 2.7) against hand values.

Published fits: F_s = 394.11 y^2 - 1.08 y + 0.6;
F_dp = -26.60 y + 18.83 v + 746.96 y^2 - 1.96 y v + 1.92 v^2 + 0.50 (v > 0);
F_dn = -20.39 y + 9.37 v - 68.62 y^2 + 53.61 y v - 10.60 v^2 - 0.73 (v < 0).

Tolerance ``rel=1e-12``: the code evaluates the same polynomial in double
precision, differing only in summation order (a few ulp).

Checks against the rounded numbers quoted in the comments (the hand
arithmetic) use the precision of the digits quoted, e.g. ``rel=1e-5`` for
six significant figures.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pneumpc.models import dynamic_friction, friction_force, static_friction
from pneumpc.params import FrictionParams

REL = 1e-12

# y = 0.05 m: F_s = 394.11 * 0.0025 - 1.08 * 0.05 + 0.6 = 0.985275 - 0.054 + 0.6 = 1.531275 N
FS_005 = 394.11 * 0.05**2 - 1.08 * 0.05 + 0.6


def test_static_friction_by_hand():
    assert FS_005 == pytest.approx(1.531275, rel=1e-12)
    assert static_friction(0.05) == pytest.approx(FS_005, rel=REL)
    # y = 0: F_s = 0.6 N ; y = 0.12: 394.11 * 0.0144 - 0.1296 + 0.6 = 5.675184 - 0.1296 + 0.6 = 6.145584 N
    assert static_friction(0.0) == pytest.approx(0.6, rel=REL)
    assert static_friction(0.12) == pytest.approx(6.145584, rel=REL)


def test_stuck_friction_balances_pneumatic_force():
    # v = 0 and |F_p| = 1.0 N < F_s(0.05) = 1.531 N: friction equals F_p, yddot = 0
    assert friction_force(0.05, 0.0, 1.0) == 1.0
    assert friction_force(0.05, 0.0, -1.0) == -1.0
    assert friction_force(0.05, 0.0, 0.0) == 0.0


def test_breakaway_both_directions():
    # v = 0 and F_p = +5 N >= F_s: F_f = +F_s = +1.531275 N (net force 3.47 N toward +y)
    assert friction_force(0.05, 0.0, 5.0) == pytest.approx(FS_005, rel=REL)
    # v = 0 and F_p = -5 N <= -F_s: F_f = -F_s
    assert friction_force(0.05, 0.0, -5.0) == pytest.approx(-FS_005, rel=REL)
    # exactly at the threshold SPEC's ">=" picks the breakaway branch (same value either way)
    assert friction_force(0.05, 0.0, FS_005) == pytest.approx(FS_005, rel=REL)
    # the SPEC remark: 10 kPa on A_a = 1e4 * pi * 0.012^2 = 4.52 N beats F_s over most of the travel
    assert friction_force(0.05, 0.0, 4.524) == pytest.approx(FS_005, rel=REL)


def test_moving_positive_by_hand():
    # y = 0.05, v = 0.2: -1.33 + 3.766 + 1.8674 - 0.0196 + 0.0768 + 0.50 = 4.8606 N
    y, v = 0.05, 0.2
    expected = -26.60 * y + 18.83 * v + 746.96 * y**2 - 1.96 * y * v + 1.92 * v**2 + 0.50
    assert expected == pytest.approx(4.8606, rel=1e-12)
    assert dynamic_friction(y, v) == pytest.approx(expected, rel=REL)
    # moving: the pneumatic force does not matter
    for fp in (-100.0, 0.0, 1.0, 100.0):
        assert friction_force(y, v, fp) == pytest.approx(expected, rel=REL)


def test_moving_negative_by_hand():
    # y = 0.05, v = -0.2: -1.0195 - 1.874 - 0.17155 - 0.5361 - 0.424 - 0.73 = -4.75515 N
    y, v = 0.05, -0.2
    expected = -20.39 * y + 9.37 * v - 68.62 * y**2 + 53.61 * y * v - 10.60 * v**2 - 0.73
    assert expected == pytest.approx(-4.75515, rel=1e-12)
    assert dynamic_friction(y, v) == pytest.approx(expected, rel=REL)
    for fp in (-100.0, 0.0, 100.0):
        assert friction_force(y, v, fp) == pytest.approx(expected, rel=REL)


def test_tiny_velocity_is_moving_in_the_prediction_rule():
    # decisions D-F6: only v == 0.0 exactly is "at rest"; 1e-12 m/s uses the dynamic fit
    # F_dp(0.05, 1e-12) ~ -1.33 + 1.8674 + 0.5 = 1.0374 N, whatever F_p is
    y = 0.05
    expected = -26.60 * y + 746.96 * y**2 + 0.50
    assert friction_force(y, 1e-12, 0.0) == pytest.approx(expected, rel=1e-9)  # v terms ~2e-11 N
    assert dynamic_friction(y, 0.0) == 0.0


def test_custom_friction_params():
    f = FrictionParams(static=(0.0, 0.0, 2.0), dynamic_pos=(0, 1.0, 0, 0, 0, 0),
                       dynamic_neg=(0, 1.0, 0, 0, 0, 0))
    assert static_friction(0.07, f) == 2.0
    assert friction_force(0.07, 0.0, 3.0, f) == 2.0
    assert friction_force(0.07, 0.0, 1.5, f) == 1.5
    assert friction_force(0.07, 0.3, 0.0, f) == pytest.approx(0.3, rel=REL)  # viscous 1 N s/m


@settings(max_examples=200, deadline=None)
@given(y=st.floats(0.0, 0.12), fp=st.floats(-50.0, 50.0))
def test_at_rest_friction_never_exceeds_static(y, fp):
    f = friction_force(y, 0.0, fp)
    fs = static_friction(y)
    assert abs(f) <= fs * (1 + 1e-15)
    # friction never pushes beyond balancing: the net force has the sign of F_p (or is 0)
    assert (fp - f) * fp >= 0.0


def test_scalar_list_array_identical_and_broadcast():
    y = [0.0, 0.03, 0.05, 0.1, 0.12]
    v = [0.0, 0.2, -0.2, 0.0, 1.0]
    fp = [0.1, 3.0, -3.0, -20.0, 0.0]
    arr = friction_force(np.array(y), np.array(v), np.array(fp))
    np.testing.assert_array_equal(arr, friction_force(y, v, fp))
    sc = [friction_force(a, b, c) for a, b, c in zip(y, v, fp)]
    assert all(isinstance(x, float) for x in sc)
    np.testing.assert_array_equal(arr, sc)
    np.testing.assert_array_equal(static_friction(np.array(y)), [static_friction(a) for a in y])
    np.testing.assert_array_equal(dynamic_friction(y, v), [dynamic_friction(a, b) for a, b in zip(y, v)])
    # (5, 1) x (3,) x scalar -> (5, 3)
    out = friction_force(np.array(y)[:, None], np.array([0.0, 0.1, -0.1]), 2.0)
    assert out.shape == (5, 3)
    assert out[2, 1] == friction_force(0.05, 0.1, 2.0)
