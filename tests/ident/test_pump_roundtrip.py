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
