"""Sliding-mode baseline (SPEC 14): the mode logic against hand-worked cases.

Every expected value below is worked out by hand from the rules in the
docstring of :mod:`pneumpc.control.smc`; the arithmetic is in the comments.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneumpc.control.smc import SMCConfig, SlidingModeController
from pneumpc.errors import PneumpcConfigError, PneumpcInputError
from pneumpc.params import DEFAULT_PARAMS
from pneumpc.signals import Measurement

P_ATM = 101325.0


def meas(y=0.06, pa=150e3, pb=150e3, pt=math.nan, n_a=0.0, n_b=0.0, t=0.0):
    return Measurement(t=t, y=y, pa=pa, pb=pb, pt=pt, n_a=n_a, n_b=n_b)


def ctrl(circuit="DPC", **kw):
    return SlidingModeController(SMCConfig(**kw), DEFAULT_PARAMS, circuit)


# ---------------------------------------------------------------- sliding variable


def test_sliding_variable_hand_values():
    c = ctrl(lam=10.0)
    # s = edot + lam e = -0.01 + 10 * 0.002 = 0.01 m/s
    assert c.sliding_variable(0.002, -0.01) == pytest.approx(0.01, abs=1e-15)
    c = ctrl(lam=10.0, tau_a=0.05)
    # + tau_a eddot = 0.05 * 0.4 = 0.02  ->  0.03 m/s
    assert c.sliding_variable(0.002, -0.01, 0.4) == pytest.approx(0.03, abs=1e-15)


def test_integral_is_clamped():
    # lam_i = 2 1/s^2, integral_limit 0.02 m/s -> |I| <= 0.01 m s; Ts = 0.01 s, e = 0.5 m
    c = ctrl(lam=10.0, lam_i=2.0, integral_limit=0.02)
    s1 = c.sliding_variable(0.5, 0.0)   # I = 0.005 -> s = 5 + 2 * 0.005 = 5.01
    assert s1 == pytest.approx(5.01)
    c.sliding_variable(0.5, 0.0)        # I = 0.010 (at the clamp)
    s3 = c.sliding_variable(0.5, 0.0)   # I would be 0.015: clamped to 0.010 -> 5.02
    assert s3 == pytest.approx(5.02)
    assert c._integral == pytest.approx(0.01)


# ---------------------------------------------------------------- levels


def _set(c, level, age=0, history=()):
    c._level, c._age = level, age
    c._abs_s.clear()
    c._abs_s.extend(history)


def test_leaving_hold_by_size():
    c = ctrl(boundary_in=0.005, boundary_out=0.01, strong_above=0.1)
    assert c.next_level(0.009) == 0      # inside the layer: hold
    assert c.next_level(0.02) == 1       # outside: weak, towards +y
    assert c.next_level(-0.02) == -1
    assert c.next_level(-0.2) == -2      # beyond strong_above: strong at once
    assert c.next_level(0.1) == 1        # strong_above itself is not beyond it


def test_boundary_layer_hysteresis():
    c = ctrl(boundary_in=0.005, boundary_out=0.01, strong_above=0.1)
    _set(c, 1, age=2, history=[0.02, 0.02, 0.0071])
    # active: stays active between boundary_in and boundary_out ...
    assert c.next_level(0.007) == 1
    # ... and returns to hold below boundary_in
    assert c.next_level(0.004) == 0
    _set(c, 0)
    assert c.next_level(0.007) == 0      # from hold the same 0.007 m/s does not start a mode


def test_weak_mode_escalates_only_when_it_does_not_restore_the_sliding_condition():
    c = ctrl(boundary_out=0.01, strong_above=1.0, judge_samples=3, approach_rate=0.0)
    # weak for 3 samples, |s| stuck at 0.05: |s| now (0.05) is not below |s| 3 samples ago
    _set(c, 1, age=3, history=[0.05, 0.05, 0.05, 0.05])
    assert c.next_level(0.05) == 2
    # the same, but |s| falling (0.05 -> 0.02): the weak mode restores the condition
    _set(c, 1, age=3, history=[0.06, 0.05, 0.04, 0.03])
    assert c.next_level(0.02) == 1
    # not judged before judge_samples samples in the mode
    _set(c, 1, age=1, history=[0.05, 0.05])
    assert c.next_level(0.05) == 1
    # approach_rate 2 m/s^2: over 3 samples |s| must fall by 2 * 3 * 0.01 = 0.06 m/s
    c = ctrl(boundary_out=0.01, strong_above=1.0, judge_samples=3, approach_rate=2.0)
    _set(c, 1, age=3, history=[0.2, 0.15, 0.12, 0.1])
    assert c.next_level(0.15) == 2       # 0.15 > 0.15 - 0.06
    _set(c, 1, age=3, history=[0.2, 0.15, 0.12, 0.1])
    assert c.next_level(0.08) == 1       # 0.08 <= 0.09


def test_sign_change_and_strong_stays():
    c = ctrl(boundary_in=0.005, boundary_out=0.01, strong_above=0.1)
    _set(c, 2, age=5, history=[0.3] * 4)
    assert c.next_level(0.05) == 2       # strong keeps until the layer or a sign change
    assert c.next_level(-0.05) == -1     # crossed the surface, beyond the layer: weak the other way
    assert c.next_level(-0.008) == 0     # crossed, but within the layer: hold


def test_rest_samples_time_hysteresis():
    c = ctrl(boundary_out=0.01, strong_above=0.5, rest_samples=4)
    _set(c, 0, age=1)                    # hold entered 2 samples ago (age + 1 = 2 < 4)
    assert c.next_level(0.3) == 0        # resting
    assert c.next_level(0.6) == 2        # but not against |s| > strong_above
    _set(c, 0, age=3)                    # 4 samples of hold: free again
    assert c.next_level(0.3) == 1


def test_dpc_pump_kept_on_for_min_charge_samples():
    for circuit, expected in (("DPC", 2), ("VC", 0)):
        c = ctrl(circuit, boundary_in=0.005, boundary_out=0.01, strong_above=0.1, min_charge_samples=5)
        _set(c, 2, age=1, history=[0.3, 0.2])   # the pump has run 2 samples (< 5)
        # s falls into the layer: DPC keeps the pump running, VC (no pump in the mode) holds
        assert c.next_level(0.001) == expected
        # a sign change beyond the layer always wins
        assert c.next_level(-0.05) == -1


# ---------------------------------------------------------------- modes


def _force_rate_exhaust_b_by_hand(y, pb):
    # ISO 6358 (SPEC 2.4) through EV2: r = P_atm / pb; choked when r <= b = 0.52
    r = P_ATM / pb
    assert r <= 0.52
    mdot = 2.93e-9 * pb * 1.185 * 1.0                 # C_choked p1 rho0 sqrt(T0/T1) [kg/s]
    A_b = math.pi * 0.012 ** 2 - math.pi * 0.003175 ** 2  # 4.2072e-4 m^2
    V_b = A_b * (0.127 - y) + 5e-6                    # SPEC 2.1 [m^3]
    return A_b * 1.4 * 287.0 * 293.15 * mdot / V_b    # A K R T mdot / V [N/s]


def test_force_rate_hand_value():
    c = ctrl()
    m = meas(y=0.06, pb=300e3)
    assert c.force_rate(m, 0.06, 5) == pytest.approx(_force_rate_exhaust_b_by_hand(0.06, 300e3), rel=1e-9)
    assert c.force_rate(m, 0.06, 1) == 0.0


def test_weak_and_strong_modes_are_ordered_by_force_rate():
    c = ctrl(exhaust_margin_Pa=20e3)
    m = meas(y=0.06, pa=150e3, pb=300e3)
    cand = c.candidates(m, 0.06, +1)
    assert sorted(mode for _, mode in cand) == [2, 5]          # charge A (pump), exhaust B
    rates = dict((mode, rate) for rate, mode in cand)
    weak, strong = (5, 2) if rates[5] < rates[2] else (2, 5)
    assert c.mode_for(m, 0.06, +1) == weak
    assert c.mode_for(m, 0.06, +2) == strong
    assert c.mode_for(m, 0.06, 0) == 1
    # towards -y: exhaust A (M4) and charge B (M3)
    assert {c.mode_for(m, 0.06, -1), c.mode_for(m, 0.06, -2)} == {3, 4}


def test_exhaust_needs_the_margin_and_charge_needs_supply():
    c = ctrl(exhaust_margin_Pa=20e3)
    # pb = 110 kPa is not above P_atm + 20 kPa: only charging A pushes towards +y
    m = meas(y=0.06, pa=150e3, pb=110e3)
    assert c.mode_for(m, 0.06, +1) == 2 and c.mode_for(m, 0.06, +2) == 2
    # DPC pump A at its stall pressure (530 kPa) delivers nothing: exhaust B only
    m = meas(y=0.06, pa=530e3, pb=300e3)
    assert c.mode_for(m, 0.06, +2) == 5
    # VC: the tank (180 kPa) below chamber A (200 kPa): no charge; pb at atmosphere: no exhaust
    v = ctrl("VC", exhaust_margin_Pa=20e3)
    m = meas(y=0.06, pa=200e3, pb=P_ATM, pt=180e3)
    assert v.mode_for(m, 0.06, +1) == 1 and v.mode_for(m, 0.06, +2) == 1


# ---------------------------------------------------------------- the step


def test_step_from_rest_towards_a_far_setpoint_charges():
    c = ctrl(lam=10.0, strong_above=0.1)
    m = meas(y=0.0, pa=P_ATM, pb=P_ATM)
    win = np.full(c.window_length, 0.03)
    # e = 0.03, v = 0 (first sample), rdot = 0: s = 10 * 0.03 = 0.3 > strong_above: strong,
    # and with both chambers at atmosphere the only way to +y is charging A (M2)
    assert c.step(m, win) == 2
    assert c.last_solve.level == 2 and c.last_solve.signal == pytest.approx(0.3)
    assert c.last_solve.fallback == ""


def test_bad_measurement_falls_back_to_m1_and_hold():
    c = ctrl()
    c._level = 2
    assert c.step(meas(y=float("nan")), np.zeros(c.window_length)) == 1
    assert "y" in c.last_solve.fallback and c._level == 0
    assert c.step(meas(), np.full(c.window_length, np.nan)) == 1
    assert "non-finite" in c.last_solve.fallback
    with pytest.raises(PneumpcInputError, match="needs exactly"):
        c.step(meas(), [0.0])


def test_observe_and_reset():
    c = ctrl()
    c.observe(meas(y=0.01), 1, True)
    assert c.estimator.y_prev == 0.01
    with pytest.raises(PneumpcInputError):
        c.observe(meas(), 7)
    c.reset()
    assert math.isnan(c.estimator.y_prev) and c._level == 0


# ---------------------------------------------------------------- configuration errors


@pytest.mark.parametrize("kw, match", [
    (dict(lam=-1.0), r"controller.lam = -1.0.*> 0"),
    (dict(lam=0.0), r"controller.lam"),
    (dict(lam_i=float("nan")), r"controller.lam_i = nan"),
    (dict(tau_a=-0.1), r"controller.tau_a"),
    (dict(boundary_in=0.02, boundary_out=0.01), r"boundary_in <= boundary_out"),
    (dict(strong_above=0.001), r"strong_above >= boundary_out"),
    (dict(judge_samples=0), r"judge_samples = 0.*integer >= 1"),
    (dict(rest_samples=1.5), r"rest_samples"),
    (dict(lookahead=-1), r"lookahead"),
    (dict(exhaust_margin_Pa=float("inf")), r"exhaust_margin_Pa"),
])
def test_bad_settings_are_clear_errors(kw, match):
    with pytest.raises(PneumpcConfigError, match=match):
        SMCConfig(**kw)


def test_unknown_key_and_wrong_config_type():
    with pytest.raises(PneumpcConfigError, match="unknown SMC config key.*'Kp'"):
        SMCConfig().replace(Kp=1.0)
    with pytest.raises(PneumpcConfigError, match="must be a SMCConfig"):
        SlidingModeController(object(), DEFAULT_PARAMS, "DPC")  # type: ignore[arg-type]
    with pytest.raises(PneumpcConfigError, match="circuit"):
        SlidingModeController(SMCConfig(), DEFAULT_PARAMS, "XYZ")
