"""Setpoint of SPEC 6.1 against values worked out by hand."""

import math

import numpy as np
import pytest

from pneumpc.errors import PneumpcConfigError
from pneumpc.experiments.trajectory import (
    cycle_end_times,
    cycloid,
    moves,
    standard_setpoint,
    trajectory_duration,
)


def test_durations():
    # 1.5 s (step and its dwell) + 3 s per pattern
    assert trajectory_duration(2) == pytest.approx(7.5)
    assert trajectory_duration(29) == pytest.approx(88.5)
    assert trajectory_duration(40) == pytest.approx(121.5)


@pytest.mark.parametrize(
    "t, expected_m",
    [
        (0.0, 0.0),
        (0.2499, 0.0),
        (0.25, 0.030),  # the step
        (1.0, 0.030),
        (1.5, 0.030),  # cycloid 1 starts
        (2.0, 0.100),  # ... and ends at 100 mm
        (2.5, 0.100),
        (3.0, 0.100),  # fall starts
        (3.5, 0.030),
        (4.5, 0.030),  # end of pattern 1
        (7.5, 0.030),  # end of the standard test
        (9.0, 0.030),  # after the last pattern the setpoint stays at 30 mm
    ],
)
def test_breakpoints(t, expected_m):
    assert standard_setpoint(t, 2) == pytest.approx(expected_m, abs=1e-12)


def test_cycloid_values_by_hand():
    h, T = 0.070, 0.5
    # s(T/2) = h (1/2 - sin(pi)/(2 pi)) = h/2 = 35 mm
    assert cycloid(0.25, h, T) == pytest.approx(0.035, abs=1e-12)
    # s(T/4) = h (1/4 - sin(pi/2)/(2 pi)) = 0.07 * (0.25 - 0.1591549) = 6.35916 mm
    assert cycloid(0.125, h, T) == pytest.approx(0.07 * (0.25 - 1 / (2 * math.pi)), abs=1e-12)
    assert cycloid(0.125, h, T) == pytest.approx(0.00635916, abs=1e-8)
    # s(3T/4) = 0.07 * (0.75 + 0.1591549) = 63.64084 mm
    assert cycloid(0.375, h, T) == pytest.approx(0.06364084, abs=1e-8)
    # velocity is zero at both ends: s(dt) ~ h (2 pi^2 / 3) (dt/T)^3, tiny
    assert cycloid(1e-4, h, T) < 1e-9
    # clipped outside [0, T]
    assert cycloid(-1.0, h, T) == 0.0
    assert cycloid(2.0, h, T) == pytest.approx(h)


def test_setpoint_on_the_cycloids():
    yd = standard_setpoint(np.array([1.625, 1.75, 1.875, 3.125, 3.25, 4.625]), 2)
    np.testing.assert_allclose(
        yd,
        [0.03635916, 0.065, 0.09364084, 0.09364084, 0.065, 0.03635916],
        atol=1e-8,
    )


def test_pattern_count():
    t = np.arange(0, 130.0, 0.01)
    for n in (2, 29, 40):
        yd = standard_setpoint(t, n)
        rises = np.sum((yd[1:] >= 0.0999999) & (yd[:-1] < 0.0999999))
        assert rises == n
        assert len(cycle_end_times(n)) == n
        assert len(moves(n)) == 1 + 2 * n


def test_moves_and_sse_windows_of_the_standard_test():
    m = moves(2)
    assert [x.kind for x in m] == ["step", "rise", "fall", "rise", "fall"]
    assert [x.dwell_end_s for x in m] == pytest.approx([1.5, 3.0, 4.5, 6.0, 7.5])
    windows = [x.sse_window for x in m]
    expected = [(1.1, 1.4), (2.6, 2.9), (4.1, 4.4), (5.6, 5.9), (7.1, 7.4)]
    for (a, b), (ea, eb) in zip(windows, expected):
        assert a == pytest.approx(ea) and b == pytest.approx(eb)
    assert [x.direction for x in m] == [1, 1, -1, 1, -1]
    # long tests: a window every 1.5 s
    w = [x.sse_window[1] for x in moves(29)]
    assert np.diff(w) == pytest.approx(np.full(58, 1.5))
    assert w[-1] == pytest.approx(88.4)
    np.testing.assert_allclose(cycle_end_times(29)[[0, 10, 28]], [4.5, 34.5, 88.5])


@pytest.mark.parametrize("bad", [-1, 2.5, "2", True])
def test_bad_pattern_count(bad):
    with pytest.raises(PneumpcConfigError, match="n_patterns"):
        standard_setpoint(0.0, bad)
