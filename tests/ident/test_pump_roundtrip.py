"""Pump surface identification round trip (SPEC 8, 2.6).

Data: PRBS tank-filling tests simulated with the published surfaces and
calibrated bounds (tank pressure noise 0.2 kPa, power noise 0.5 W, motor
equation noise 5 RPM). The fitted surfaces must lie within 5 % RMS of the
true ones over the data's domain (the populated bins) and be exactly zero
at zero speed.
"""

from __future__ import annotations

import numpy as np
import pytest

from pneumpc.ident import fit_pump
from pneumpc.ident.pump import N_TERMS
from pneumpc.models import pump_mass_flow, pump_power
from pneumpc.models.pump import poly9


def _domain(fit, bins):
    p = fit.params
    n = p.n_min + bins["n_star"] * (p.n_max - p.n_min)
    P = p.P_min + bins["P_star"] * (p.P_max - p.P_min)
    return n, P


@pytest.fixture(scope="module")
def fits(pump_data):
    return {k: fit_pump(d.frame, pump=k) for k, d in pump_data.items()}


def _rel_rms(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


@pytest.mark.parametrize("pump", ["A", "B"])
def test_flow_surface_within_5_percent(fits, pump_data, pump):
    fit, true = fits[pump], pump_data[pump].truth["pump"]
    n, P = _domain(fit, fit.bins_flow)
    assert _rel_rms(pump_mass_flow(n, P, fit.params), pump_mass_flow(n, P, true)) < 0.05


@pytest.mark.parametrize("pump", ["A", "B"])
def test_power_surface_within_5_percent(fits, pump_data, pump):
    fit, true = fits[pump], pump_data[pump].truth["pump"]
    n, P = _domain(fit, fit.bins_power)
    assert _rel_rms(pump_power(n, P, fit.params), pump_power(n, P, true)) < 0.05


@pytest.mark.parametrize("pump", ["A", "B"])
def test_exactly_zero_at_zero_speed(fits, pump):
    p = fits[pump].params
    for c in (p.flow_coeffs, p.power_coeffs):
        assert [c[i] for i in range(9) if i not in N_TERMS] == [0.0, 0.0, 0.0]
        for Ps in (0.0, 0.3, 1.0):
            assert poly9(np.asarray(c), 0.0, Ps) == 0.0
    assert pump_mass_flow(0.0, 3e5, p) == 0.0
    assert pump_power(0.0, 3e5, p) == p.p_min == 0.0


@pytest.mark.parametrize("pump", ["A", "B"])
def test_ten_step_prediction(fits, pump):
    # the source reports MEANAE 0.03-0.21 kPa, MAXAE 0.05-0.39 kPa on its rig
    assert fits[pump].meanae_kPa < 0.2
    assert fits[pump].maxae_kPa < 1.0


def test_bounds_are_the_data_range(fits, pump_data):
    f = pump_data["A"].frame
    p = fits["A"].params
    assert p.n_min == 0.0 and p.n_max == pytest.approx(f.speed_rpm.max())
    assert p.P_min == pytest.approx(f.p_tank_Pa.min(), abs=1e3)
    assert p.P_max == pytest.approx(f.p_tank_Pa.max(), abs=1e3)
    assert p.arx == pump_data["A"].truth["pump"].arx  # carried over, not identified here


def test_given_bounds(pump_data):
    """Fitting in pump A's published bounds (D-F12) recovers the published surfaces' values."""
    from pneumpc.params import DEFAULT_PARAMS

    pa = DEFAULT_PARAMS.pumps.A
    fit = fit_pump(pump_data["B"].frame, pump="B", n_max=pa.n_max,
                   pressure_bounds=(pa.P_min, pa.P_max), power_max=pa.p_max)
    p = fit.params
    assert (p.n_max, p.P_min, p.P_max, p.p_max) == (pa.n_max, pa.P_min, pa.P_max, pa.p_max)
    n, P = _domain(fit, fit.bins_flow)
    true = pump_data["B"].truth["pump"]
    assert _rel_rms(pump_mass_flow(n, P, p), pump_mass_flow(n, P, true)) < 0.05


BOUNDS_CASES = [
    {"n_max": 2000.0},                            # most running samples above n_max
    {"pressure_bounds": (101325.0, 300e3)},       # the top third of the fill above P_max
    {"n_max": 9000.0, "pressure_bounds": (50e3, 900e3), "power_max": 400.0},  # wider than the data
]


@pytest.mark.parametrize("bounds", BOUNDS_CASES)
def test_given_bounds_do_not_change_the_surface(fits, pump_data, bounds):
    """Samples outside given bounds are fitted where they are, not clipped onto the edge.

    The 9-term polynomial spans the same functions of (n, P) whatever the
    (affine) normalisation, and the bins span the data, so the surface in
    physical units is the same as with the default bounds. Clipping used to
    give 3.5x the true flow at 4300 RPM / 300 kPa with n_max = 2000, and
    -15 % with P_max = 300 kPa.
    """
    true = pump_data["A"].truth["pump"]
    ref = fits["A"].params
    fit = fit_pump(pump_data["A"].frame, pump="A", **bounds)
    assert fit.params.n_max == bounds.get("n_max", ref.n_max)
    n = np.array([4300.0, 4300.0, 3000.0, 2000.0])
    P = np.array([300e3, 150e3, 400e3, 200e3])
    np.testing.assert_allclose(pump_mass_flow(n, P, fit.params), pump_mass_flow(n, P, ref), rtol=1e-6)
    np.testing.assert_allclose(pump_power(n, P, fit.params), pump_power(n, P, ref), rtol=1e-6)
    assert pump_mass_flow(4300.0, 300e3, fit.params) == pytest.approx(
        pump_mass_flow(4300.0, 300e3, true), rel=0.05)
    assert fit.meanae_kPa == pytest.approx(fits["A"].meanae_kPa, rel=1e-6)
    narrower = "power_max" not in bounds
    assert (fit.n_outside_bounds > 0) == narrower
    assert fit.to_dict()["samples_outside_bounds"] == fit.n_outside_bounds


def test_prediction_errors_in_sample_unless_validation_record(fits, pump_data):
    """MEANAE/MAXAE are in-sample by default, and say so; a second record validates."""
    from pneumpc.ident import experiments as ex

    f = fits["A"]
    assert f.prediction_in_sample and "in-sample" in f.to_dict()["prediction_record"]
    same = fit_pump(pump_data["A"].frame, validation_data=pump_data["A"].frame)
    assert not same.prediction_in_sample and same.to_dict()["prediction_record"] == "validation record"
    assert (same.meanae_kPa, same.maxae_kPa) == (f.meanae_kPa, f.maxae_kPa)
    other = ex.simulate_pump_prbs("A", seed=99).frame
    val = fit_pump(pump_data["A"].frame, validation_data=other)
    assert val.params == f.params
    assert val.meanae_kPa != f.meanae_kPa
    assert val.meanae_kPa < 0.2 and val.maxae_kPa < 1.0  # as test_ten_step_prediction


def test_narrow_given_bounds_are_not_mistaken_for_a_short_test(fits, pump_data):
    """The 20 kPa minimum applies to the data's pressure span, not to the bounds."""
    fit = fit_pump(pump_data["A"].frame, pressure_bounds=(101325.0, 111325.0))
    assert pump_mass_flow(4300.0, 300e3, fit.params) == pytest.approx(
        pump_mass_flow(4300.0, 300e3, fits["A"].params), rel=1e-6)
