"""PID-PWM baseline (SPEC 14): duty, dead band, anti-windup, PWM and chamber choice
against hand-worked cases (rules of :mod:`pneumpc.control.pid`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneumpc.control.pid import PIDConfig, PIDPWMController
from pneumpc.errors import PneumpcConfigError
from pneumpc.experiments.config import apply_overrides
from pneumpc.experiments.registry import get_experiment
from pneumpc.params import DEFAULT_PARAMS
from pneumpc.signals import Measurement

P_ATM = 101325.0


def meas(y=0.06, pa=150e3, pb=150e3, pt=math.nan):
    return Measurement(t=0.0, y=y, pa=pa, pb=pb, pt=pt, n_a=0.0, n_b=0.0)


def ctrl(circuit="DPC", **kw):
    return PIDPWMController(PIDConfig(**kw), DEFAULT_PARAMS, circuit)


def test_duty_hand_values():
    c = ctrl(Kp=60.0, Kd=3.0, Ki=0.0, deadband_m=0.5e-3)
    # u = Kp e + Kd edot = 60 * 0.005 + 3 * (-0.02) = 0.3 - 0.06 = 0.24
    assert c.duty(0.005, -0.02) == pytest.approx(0.24)
    # 60 * 0.03 = 1.8 -> saturated to 1; -1.8 -> -1
    assert c.duty(0.03, 0.0) == 1.0 and c.duty(-0.03, 0.0) == -1.0
    # dead band: |e| = 0.4 mm <= 0.5 mm -> 0, whatever the rate
    assert c.duty(0.0004, 0.5) == 0.0


def test_integral_conditional_and_clamped():
    c = ctrl(Kp=10.0, Kd=0.0, Ki=10.0, integral_limit=0.3, deadband_m=0.0)
    # e = 0.05: pd = 0.5; I = 0.05 * 0.01 = 5e-4 -> u = 0.5 + 10 * 5e-4 = 0.505
    assert c.duty(0.05, 0.0) == pytest.approx(0.505)
    for _ in range(200):
        c.duty(0.05, 0.0)
    # |Ki I| <= 0.3 -> I <= 0.03 m s; u = 0.5 + 0.3 = 0.8
    assert c._integral == pytest.approx(0.03)
    assert c.duty(0.05, 0.0) == pytest.approx(0.8)
    # saturated and growing: the integral does not wind up (Kp e alone is 3 > 1)
    w = ctrl(Kp=60.0, Kd=0.0, Ki=10.0, integral_limit=0.3, deadband_m=0.0)
    assert w.duty(0.05, 0.0) == 1.0 and w._integral == 0.0
    # ... but integrating that brings the duty back towards [-1, 1] is kept: Kd = 3,
    # e = -0.01, edot = 0.6 -> pd = -0.6 + 1.8 = 1.2; u_old = 1.2 + 10 * 0.02 = 1.4 (saturated),
    # I -> 0.02 - 0.0001 = 0.0199 gives u_new = 1.399 < 1.4: accepted
    w = ctrl(Kp=60.0, Kd=3.0, Ki=10.0, integral_limit=0.3, deadband_m=0.0)
    w._integral = 0.02
    assert w.duty(-0.01, 0.6) == 1.0
    assert w._integral == pytest.approx(0.0199)
    # the opposite: e = 0.01, edot = 0 -> pd = 0.6, u_old = 0.8, u_new = 0.6 + 0.201 = 0.801 <= 1: kept
    w._integral = 0.02
    w.duty(0.01, 0.0)
    assert w._integral == pytest.approx(0.0201)
    # the dead band freezes it: |e| = 0.1 mm <= 0.5 mm
    b = ctrl(Kp=60.0, Ki=10.0, deadband_m=0.5e-3)
    b._integral = 0.02
    assert b.duty(0.0001, 0.0) == 0.0 and b._integral == 0.02


def test_pulse_samples_round_half_up_and_min_on():
    c = ctrl(pwm_period_s=0.05)                  # N = 5 samples
    assert c.N == 5
    assert [c.pulse_samples(u) for u in (0.0, 0.1, 0.44, 0.5, 0.9, -1.0)] == [0, 1, 2, 3, 5, 5]
    # 0.1 * 5 = 0.5 -> 1 (half up); 0.44 * 5 = 2.2 -> 2; 0.5 * 5 = 2.5 -> 3
    c2 = ctrl(pwm_period_s=0.05, min_on_samples=2)
    assert c2.pulse_samples(0.1) == 0 and c2.pulse_samples(0.3) == 2


def test_pwm_period_latches_duty_and_mode():
    c = ctrl(Kp=60.0, Kd=0.0, Ki=0.0, deadband_m=0.0, pwm_period_s=0.05, exhaust_above_Pa=200e3)
    m = meas(y=0.05, pa=150e3, pb=150e3)
    win = np.full(c.window_length, 0.05 + 0.004)       # e = 4 mm -> u = 0.24 -> 1 on-sample
    modes = []
    for k in range(10):
        y = 0.05 if k < 5 else 0.05 - 0.006        # second period: e = 10 mm -> u = 0.6 -> 3
        modes.append(c.step(meas(y=y, pa=150e3, pb=150e3), win))
    # pb = 150 kPa is not above 200 kPa: towards +y charge A (M2)
    assert modes == [2, 1, 1, 1, 1, 2, 2, 2, 1, 1]
    # the duty changing inside a period does not change that period
    c.reset()
    out = [c.step(m, win)]
    out += [c.step(meas(y=0.0, pa=150e3, pb=150e3), win) for _ in range(4)]  # large error now
    assert out == [2, 1, 1, 1, 1]


def test_chamber_choice():
    c = ctrl(exhaust_above_Pa=200e3)
    # +y with pb = 250 kPa above 200 kPa: exhaust B (M5); with pb = 150 kPa: charge A (M2)
    assert c.mode_for(meas(pa=150e3, pb=250e3), 0.06, 0.5) == 5
    assert c.mode_for(meas(pa=150e3, pb=150e3), 0.06, 0.5) == 2
    # -y with pa = 250 kPa: exhaust A (M4); pa = 150 kPa: charge B (M3)
    assert c.mode_for(meas(pa=250e3, pb=150e3), 0.06, -0.5) == 4
    assert c.mode_for(meas(pa=150e3, pb=150e3), 0.06, -0.5) == 3
    assert c.mode_for(meas(), 0.06, 0.0) == 1
    # DPC pump A at stall (530 kPa) cannot charge: exhaust B instead (pb above atmosphere)
    assert c.mode_for(meas(pa=530e3, pb=150e3), 0.06, 0.5) == 5
    # VC: tank (180 kPa) below chamber A (190 kPa): no charge -> exhaust B; and with B at
    # atmosphere nothing pushes towards +y -> M1
    v = ctrl("VC", exhaust_above_Pa=200e3)
    assert v.mode_for(meas(pa=190e3, pb=150e3, pt=180e3), 0.06, 0.5) == 5
    assert v.mode_for(meas(pa=190e3, pb=P_ATM, pt=180e3), 0.06, 0.5) == 1


def test_bad_measurement_cancels_the_pulse():
    c = ctrl(Kp=60.0, Kd=0.0, deadband_m=0.0, pwm_period_s=0.05)
    win = np.full(c.window_length, 0.07)
    assert c.step(meas(y=0.05), win) == 2           # u = 1 -> 5 on-samples, M2
    assert c.step(meas(y=0.05, pa=float("nan")), win) == 1
    assert "pa" in c.last_solve.fallback
    assert c.step(meas(y=0.05), win) == 1           # the rest of that pulse is cancelled


@pytest.mark.parametrize("kw, match", [
    (dict(Kp=-1.0), r"controller.Kp = -1.0"),
    (dict(Kd=float("nan")), r"controller.Kd = nan"),
    (dict(Ki=-0.1), r"controller.Ki"),
    (dict(deadband_m=-1e-3), r"deadband_m"),
    (dict(integral_limit=1.5), r"integral_limit.*\[0, 1\]"),
    (dict(pwm_period_s=0.0), r"pwm_period_s = 0.0.*> 0"),
    (dict(min_on_samples=0), r"min_on_samples"),
])
def test_bad_settings_are_clear_errors(kw, match):
    with pytest.raises(PneumpcConfigError, match=match):
        PIDConfig(**kw)


def test_pwm_period_must_be_whole_samples():
    with pytest.raises(PneumpcConfigError, match=r"pwm_period_s = 0.025 s is not a whole number of samples.*0.02 or 0.03"):
        ctrl(pwm_period_s=0.025)
    with pytest.raises(PneumpcConfigError, match=r"min_on_samples = 6 is longer than the PWM period of 5"):
        ctrl(pwm_period_s=0.05, min_on_samples=6)
    # the same check when the experiment is configured, before anything runs
    with pytest.raises(PneumpcConfigError, match="pwm_period_s"):
        apply_overrides(get_experiment("DPC-PID"), {"controller.pwm_period_s": "0.025"})
    with pytest.raises(PneumpcConfigError, match=r"controller.Kp = -5.0"):
        apply_overrides(get_experiment("VC-PID"), {"controller.Kp": "-5"})
