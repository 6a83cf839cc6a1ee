"""Calibration facts of SPEC 2.6 on the VC plant (pre-charge, +-5 %)."""

from __future__ import annotations

import json

import pytest

from pneumpc.models.pump import power_bound_for_peak
from pneumpc.params import DEFAULT_PARAMS
from pneumpc.plant.calibration import (
    PUBLISHED_PRECHARGE,
    calibrate_p_max,
    params_with_bounds,
    precharge,
)


def test_default_bounds_meet_the_precharge_fact_within_5_percent():
    r = precharge()
    # published: 6.43 s and 412.73 J from atmosphere to 200 kPa with pump A at 4300 RPM
    assert r.time_s == pytest.approx(PUBLISHED_PRECHARGE["time_s"], rel=0.05)
    assert r.energy_J == pytest.approx(PUBLISHED_PRECHARGE["energy_J"], rel=0.05)
    assert r.worst_residual < 0.05
    # the measured (5 Hz filtered) pressure crosses 200 kPa a few samples after the truth
    assert 0.0 < r.time_s - r.time_true_s < 0.1
    assert r.P_max == DEFAULT_PARAMS.pumps.A.P_max and r.n_tank == 1.0


def test_params_with_bounds_keeps_p_max_tied_to_the_130_W_peak():
    p = params_with_bounds(DEFAULT_PARAMS, P_max=450e3, n_max=4300.0)
    A = p.pumps.A
    assert A.P_max == 450e3 and A.n_max == 4300.0 and p.pumps.B.P_max == 450e3
    assert A.p_max == pytest.approx(power_bound_for_peak(A), rel=1e-12)
    assert power_bound_for_peak(DEFAULT_PARAMS.pumps.A) == pytest.approx(
        DEFAULT_PARAMS.pumps.A.p_max, rel=1e-9)


def test_p_max_search_does_not_get_worse_than_the_defaults():
    best = calibrate_p_max(4700.0, 1.0)
    assert best.worst_residual <= precharge().worst_residual + 1e-9
    assert 350e3 <= best.P_max <= 650e3
    json.dumps(best.to_dict())
