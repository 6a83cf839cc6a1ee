"""Motor ARX under white noise on the measured speed (SPEC 15, SPEC 2.6).

Data: an independent 80 s PRBS record (0/4300 RPM pulses up to 1.5 s) of
the published pump-A ARX, 5 RPM RMS white noise added to the measured
speed only (a speed encoder). One-step least squares is biased there (it
selects an over-sized structure); the output-error estimator must select
(na, nb, delay) = (2, 1, 2) with every coefficient within 1 %, over 8 seeds.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from pneumpc.cli import main
from pneumpc.errors import PneumpcInputError
from pneumpc.ident import experiments as ex
from pneumpc.ident import fit_arx
from pneumpc.ident.arx import fit_arx_orders, simulate_output
from pneumpc.models import arx_simulate
from pneumpc.params import DEFAULT_PARAMS

TRUE = DEFAULT_PARAMS.pumps.A.arx


def _record(seed: int, noise: float = 5.0):
    return ex.simulate_pump_prbs("A", seed=seed, stop_pressure=float("inf"), speed_noise="output",
                                 speed_noise_rpm=noise).frame


def _rel_err(fit) -> float:
    got = np.r_[fit.params.a, fit.params.b]
    return float(np.max(np.abs(got / np.r_[TRUE.a, TRUE.b] - 1.0)))


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(8))
def test_output_error_recovers_structure_and_coefficients(seed):
    fit = fit_arx(_record(1000 + seed))  # default estimator: output error
    assert fit.estimator == "oe"
    assert (fit.na, fit.nb, fit.params.delay) == (2, 1, 2)
    assert _rel_err(fit) < 0.01
    j = fit.to_dict()
    assert j["estimator"] == "oe" and "simulation error" in j["estimator_description"]
    assert j["fp_sim"] > 99.0


def test_least_squares_is_biased_under_output_noise():
    """The defect the output-error estimator fixes (SPEC 15): LS picks an over-sized model."""
    d = _record(1000)
    ls = fit_arx(d, estimator="ls")
    assert (ls.na, ls.nb, ls.params.delay) != (2, 1, 2)
    # even with the true structure imposed, the LS coefficients miss by more than 1 %
    fixed = fit_arx(d, orders=(2, 1, 2), estimator="ls")
    assert _rel_err(fixed) > 0.01
    assert _rel_err(fit_arx(d, orders=(2, 1, 2), estimator="oe")) < 0.01


@pytest.mark.parametrize("estimator", ["ls", "iv", "oe"])
def test_noise_free_record_is_recovered_exactly(estimator):
    d = _record(7, noise=0.0)
    fit = fit_arx(d, estimator=estimator)
    assert (fit.na, fit.nb, fit.params.delay) == (2, 1, 2)
    np.testing.assert_allclose(fit.params.a, TRUE.a, rtol=1e-6)
    np.testing.assert_allclose(fit.params.b, TRUE.b, rtol=1e-6)


def test_simulation_starts_from_measured_state():
    """A record that does not start at rest: the simulation takes the first samples as its state."""
    u = ex.prbs_setpoint(3000, 0.01, seed=5)
    y = arx_simulate(u, TRUE)[500:]
    u = u[500:]
    ys = simulate_output(y, u, TRUE)
    np.testing.assert_allclose(ys, y, atol=1e-6)
    m = fit_arx_orders(y, u, 2, 1, 2, "oe")
    np.testing.assert_allclose(np.r_[m.a, m.b], np.r_[TRUE.a, TRUE.b], rtol=1e-6)


@pytest.mark.parametrize("bad", ["ml", "", None, 3])
def test_bad_estimator_is_input_error(bad):
    with pytest.raises(PneumpcInputError, match="estimator"):
        fit_arx(_record(1, noise=0.0), estimator=bad)


def test_cli_estimator_option(tmp_path):
    data = tmp_path / "arx.csv"
    assert main(["identify", "simulate", "arx", "--out", str(data), "--seed", "4",
                 "--speed-noise", "output"]) in (None, 0)
    for est in ("oe", "ls"):
        out = tmp_path / est
        args = ["identify", "arx", str(data), "--out", str(out)]
        assert main(args + (["--estimator", est] if est != "oe" else [])) in (None, 0)
        j = json.loads((out / "params.json").read_text())
        assert j["estimator"] == est
        if est == "oe":
            assert (j["na"], j["nb"], j["delay"]) == (2, 1, 2)
            np.testing.assert_allclose(j["a"] + j["b"], list(TRUE.a) + list(TRUE.b), rtol=0.01)
