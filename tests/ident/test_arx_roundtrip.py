"""Motor ARX identification round trip (SPEC 8, 2.6).

Data: the published ARX driven by the PRBS setpoint for 80 s with white
equation noise of 5 RPM RMS (the ARX noise structure, for which least
squares is unbiased). The selection must return na=2, nb=1, delay=2 and
the coefficients within 1 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from pneumpc.errors import PneumpcInputError
from pneumpc.ident import fit_arx, fit_arx_orders, fit_percentage, k_step_predict
from pneumpc.models import arx_simulate
from pneumpc.params import ARXParams


@pytest.mark.parametrize("pump", ["A", "B"])
def test_structure_and_coefficients(arx_data, pump):
    d = arx_data[pump]
    fit = fit_arx(d.frame)
    true = d.truth["pump"].arx
    assert (fit.na, fit.nb, fit.params.delay) == (2, 1, 2)
    np.testing.assert_allclose(fit.params.a, true.a, rtol=0.01)
    np.testing.assert_allclose(fit.params.b, true.b, rtol=0.01)
    assert fit.params.dc_gain == pytest.approx(1.0, abs=0.02)
    # 1-step FP near 100 % (noise only); the multi-step FPs decrease with the horizon
    assert fit.fp[1] > fit.fp[6] > fit.fp[9] > 90.0


def test_k_step_prediction_is_exact_without_noise():
    u = np.repeat([0.0, 4300.0, 0.0, 4300.0], 120)
    m = ARXParams(a=(1.777, -0.7913), b=(0.0143,), delay=2)
    y = arx_simulate(u, m)
    for k in (1, 6, 9):
        yh = k_step_predict(y, u, m, k)
        ok = np.isfinite(yh)
        np.testing.assert_allclose(yh[ok], y[ok], atol=1e-9)
        assert fit_percentage(y, yh) == pytest.approx(100.0)


def test_k_step_prediction_by_hand():
    """n^[t|t-2] for a first-order model a=0.5, b0=1, d=0: 0.5*(0.5 y[t-2] + u[t-1]) + u[t]."""
    y = np.array([1.0, 2.0, 3.0, 5.0, 8.0])
    u = np.array([0.0, 1.0, 0.0, 1.0, 0.0])
    m = ARXParams(a=(0.5,), b=(1.0,), delay=0)
    yh = k_step_predict(y, u, m, 2)
    assert yh[4] == pytest.approx(0.5 * (0.5 * y[2] + u[3]) + u[4])


def test_fixed_orders(arx_data):
    fit = fit_arx(arx_data["A"].frame, orders=(2, 1, 2))
    assert len(fit.candidates) == 1


def test_too_few_samples_for_orders():
    u = np.tile(np.repeat([0.0, 4300.0], 10), 3)  # 60 samples
    y = arx_simulate(u)
    data = {"time_s": np.arange(u.size) * 0.01, "setpoint_rpm": u, "speed_rpm": y}
    with pytest.raises(PneumpcInputError, match="too few samples"):
        fit_arx(data, orders=(4, 3, 5))
    with pytest.raises(PneumpcInputError, match="too few samples"):
        fit_arx(data)  # the default selection grid needs more data too


@pytest.mark.parametrize("orders", [(2.0, 1, 2), (2, 1.5, 2), ("2", 1, 2), (2, 1), (2, 0, 2), (2, 1, -1), 2])
def test_bad_orders_are_input_errors(arx_data, orders):
    """Non-integer orders (even 2.0) used to reach range() and raise a bare TypeError."""
    with pytest.raises(PneumpcInputError, match="orders"):
        fit_arx(arx_data["A"].frame, orders=orders)


def test_bad_ranges_are_input_errors(arx_data):
    with pytest.raises(PneumpcInputError, match="three integers"):
        fit_arx(arx_data["A"].frame, na_range=[1.0, 2.0])
    with pytest.raises(PneumpcInputError, match="must not be empty"):
        fit_arx(arx_data["A"].frame, delay_range=[])
    y = arx_data["A"].frame.speed_rpm.to_numpy()
    with pytest.raises(PneumpcInputError, match="three integers"):
        fit_arx_orders(y, y, 2.0, 1, 2)


def test_numpy_integer_orders_accepted(arx_data):
    fit = fit_arx(arx_data["A"].frame, orders=tuple(np.array([2, 1, 2])))
    assert (fit.na, fit.nb, fit.params.delay) == (2, 1, 2)


@pytest.mark.parametrize("pump", ["A", "B"])
def test_fp_is_out_of_sample(arx_data, pump):
    """fp_k scores the model estimated on the estimation part only, on the validation part (SPEC 8).

    It used to score the whole-record refit, whose coefficients had seen the
    validation part. The refit is still what ``params`` returns.
    """
    d = arx_data[pump].frame
    y, u = d.speed_rpm.to_numpy(), d.setpoint_rpm.to_numpy()
    fit = fit_arx(d)
    est = fit_arx_orders(y[:fit.split], u[:fit.split], fit.na, fit.nb, fit.params.delay, fit.estimator)
    assert fit.params_estimation == est
    assert fit.params == fit_arx_orders(y, u, fit.na, fit.nb, fit.params.delay, fit.estimator)
    for k in (1, 6, 9):
        yh = k_step_predict(y, u, est, k)
        yh[:fit.split] = np.nan
        assert fit.fp[k] == fit_percentage(y, yh)
    # the selection's own score of the chosen structure is the same out-of-sample number
    chosen = [c for c in fit.candidates
              if (c["na"], c["nb"], c["delay"]) == (fit.na, fit.nb, fit.params.delay)]
    assert chosen[0]["fp_val_9"] == fit.fp[9]
    j = fit.to_dict()
    assert j["estimation_model"]["a"] == list(est.a) and "out-of-sample" in j["fp_model"]
