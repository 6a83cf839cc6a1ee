"""The plant-side calibration levers of SPEC 16.1: motor time scale, static / dynamic friction
scales, extra valve and pump lags. Each is checked against what it must do by construction."""

import math

import numpy as np
import pytest

from pneumpc.errors import PneumpcConfigError
from pneumpc.models.pump import time_scaled_arx
from pneumpc.params import DEFAULT_PARAMS
from pneumpc.plant import PlantOptions
from _literal import DPCPlant, VCPlant  # the literal reading (D-WF6)


ARX_A = DEFAULT_PARAMS.pumps.A.arx


def _step_response(a, b, delay, n=200):
    y = np.zeros(n)
    for k in range(n):
        ar = sum(a[i] * (y[k - 1 - i] if k - 1 - i >= 0 else 0.0) for i in range(len(a)))
        ex = sum(b[j] * (1.0 if k - delay - j >= 0 else 0.0) for j in range(len(b)))
        y[k] = ar + ex
    return y


def _rise_samples(y):
    return int(np.argmax(y >= 0.9 * y[-1])) - int(np.argmax(y >= 0.1 * y[-1]))


def test_time_scale_one_is_the_identity():
    a, b = time_scaled_arx(ARX_A.a, ARX_A.b, 1.0)
    assert a.tolist() == list(ARX_A.a) and b.tolist() == list(ARX_A.b)


@pytest.mark.parametrize("scale", [0.5, 1.75, 2.0, 3.0])
def test_time_scale_maps_each_pole_and_keeps_the_gain(scale):
    a, b = time_scaled_arx(ARX_A.a, ARX_A.b, scale)
    p0 = np.sort_complex(np.roots([1.0, -ARX_A.a[0], -ARX_A.a[1]]))
    p1 = np.sort_complex(np.roots([1.0, -a[0], -a[1]]))
    np.testing.assert_allclose(p1, np.sort_complex(p0 ** scale), rtol=1e-10)
    assert b.sum() / (1.0 - a.sum()) == pytest.approx(ARX_A.dc_gain, rel=1e-12)


def test_time_scale_two_halves_the_rise_time():
    # printed ARX: poles 0.889 (|z|), 10-90 % rise in ~20 samples; twice as fast -> about half
    y1 = _step_response(ARX_A.a, ARX_A.b, ARX_A.delay)
    a, b = time_scaled_arx(ARX_A.a, ARX_A.b, 2.0)
    y2 = _step_response(a, b, ARX_A.delay)
    r1, r2 = _rise_samples(y1), _rise_samples(y2)
    assert r1 >= 15 and abs(r2 - r1 / 2) <= 1.0


def test_time_scale_refuses_a_pole_on_the_negative_axis():
    with pytest.raises(PneumpcConfigError, match="negative real axis"):
        time_scaled_arx([-0.5], [1.5], 2.0)


def _run(plant, modes):
    plant.reset()
    out = []
    for m in modes:
        meas = plant.step(m)
        out.append(meas)
    return out


def test_motor_time_scale_speeds_up_the_plant_motor():
    slow = _run(DPCPlant(), [2] * 30)
    fast = _run(DPCPlant(options=PlantOptions(motor_time_scale=2.0)), [2] * 30)
    k = 12
    assert fast[k].n_a > 1.5 * slow[k].n_a > 0
    # the delays are unchanged: the motor starts in the same sample
    first = lambda run: next(i for i, m in enumerate(run) if m.n_a > 0)  # noqa: E731
    assert first(slow) == first(fast)


def test_valve_extra_delay_delays_the_valves_by_whole_samples():
    modes = [4] + [1] * 9        # exhaust A for one sample, carriage pressed on its stop at y = 0
    base = VCPlant()
    lag = VCPlant(options=PlantOptions(valve_extra_delay=1))
    kw = dict(pa=1.5e5, pb=2e5, pt=2e5, pa_meas=1.5e5, pb_meas=2e5, pt_meas=2e5)
    seq = []
    for plant in (base, lag):
        plant.reset(**kw)
        seq.append([plant.step(m) and plant.true_state()["pa"] for m in modes])
    d = base.delay
    # nothing moves before the delay; the lagged plant starts one sample later, same drop
    assert seq[0][d - 1] == 1.5e5 and seq[0][d] < 1.4e5
    assert seq[1][d] == 1.5e5 and seq[1][d + 1] == pytest.approx(seq[0][d], rel=1e-12)


def test_pump_extra_delay_delays_only_the_motor():
    base = _run(DPCPlant(), [2] * 15)
    lag = _run(DPCPlant(options=PlantOptions(pump_extra_delay=1)), [2] * 15)
    for k in range(1, 14):
        assert lag[k + 1].n_a == pytest.approx(base[k].n_a, rel=1e-12, abs=1e-12)


def test_friction_scales_are_separate():
    p = DPCPlant(options=PlantOptions(static_friction_scale=0.5, dynamic_friction_scale=1.5,
                                      friction_scale=2.0))
    q = DPCPlant()
    np.testing.assert_allclose(p._pk.fr_static, q._pk.fr_static * 1.0)
    np.testing.assert_allclose(p._pk.fr_pos, q._pk.fr_pos * 3.0)
    np.testing.assert_allclose(p._pk.fr_neg, q._pk.fr_neg * 3.0)


@pytest.mark.parametrize("kw, match", [
    (dict(motor_time_scale=5.0), "motor_time_scale"),
    (dict(motor_time_scale=0.0), "motor_time_scale"),
    (dict(valve_extra_delay=-1), "valve_extra_delay"),
    (dict(pump_extra_delay=1.5), "pump_extra_delay"),
    (dict(static_friction_scale=-0.1), "static_friction_scale"),
])
def test_bad_values_are_refused_by_name(kw, match):
    with pytest.raises(PneumpcConfigError, match=match):
        PlantOptions(**kw)


def test_defaults_change_nothing():
    # every new lever at its default: the plant is the 0.2 plant, bit for bit
    a = _run(DPCPlant(), [2] * 20 + [5] * 10 + [3] * 20)
    b = _run(DPCPlant(options=PlantOptions(motor_time_scale=1.0, static_friction_scale=1.0,
                                           dynamic_friction_scale=1.0, valve_extra_delay=0,
                                           pump_extra_delay=0)), [2] * 20 + [5] * 10 + [3] * 20)
    assert all(x == y for x, y in zip(a, b))
    assert not math.isnan(a[-1].y)
