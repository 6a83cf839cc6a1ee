"""The velocity estimator (control/estimator.py): SPEC 3 backward difference, D-C3, D-C8."""

from __future__ import annotations

import math

import pytest

from pneumpc.control.estimator import VelocityEstimator

TS = 0.01


def test_backward_difference_worked_by_hand():
    est = VelocityEstimator(TS, 0.0, 0.12)
    assert est.velocity(0.05) == 0.0                 # no previous position: 0
    est.accept(0.05)
    # (0.0512 - 0.05) / 0.01 = 0.12 m/s
    assert est.velocity(0.0512) == pytest.approx(0.12, rel=1e-12)


def test_gap_after_rejected_samples_spans_the_time_since_the_last_valid_position():
    est = VelocityEstimator(TS, 0.0, 0.12)
    est.accept(0.05)
    est.reject(math.nan)
    est.reject(None)
    assert est.gap == 3
    # 3 mm over 3 samples = 0.1 m/s (not 0.3 m/s)
    assert est.velocity(0.053) == pytest.approx(0.1, rel=1e-12)


def test_a_rejected_but_nearly_plausible_position_still_serves():
    est = VelocityEstimator(TS, 0.0, 0.12, y_margin=0.005)
    est.accept(0.05)
    est.reject(0.123)                 # 3 mm beyond the stop: clamped, kept (D-C8)
    assert est.y_prev == 0.12 and est.gap == 1
    est.reject(0.2)                   # far outside: not kept
    assert est.y_prev == 0.12 and est.gap == 2


@pytest.mark.parametrize("zero, expected", [(True, 0.0), (False, -0.5)])
def test_velocity_into_a_stop(zero, expected):
    est = VelocityEstimator(TS, 0.0, 0.12, zero_into_stops=zero)
    est.accept(0.005)
    assert est.velocity(0.0) == pytest.approx(expected)


def test_copy_is_independent():
    est = VelocityEstimator(TS, 0.0, 0.12)
    est.accept(0.01)
    c = est.copy()
    est.accept(0.02)
    assert c.y_prev == 0.01 and est.y_prev == 0.02
