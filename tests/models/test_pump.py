"""Pump flow, power, motor ARX and the power bound (SPEC 2.6).

Hand values evaluate the published polynomials, transcribed below term by
term from SPEC 2.6, with the calibrated normalisation bounds written as
literals: n_min = 0, n_max = 4700 RPM, P_min = 101325 Pa, P_max = 500 kPa,
p_min = 0 W, p_max = 155.53466373319108 W (docs/assumptions.md).

Checks against the rounded numbers quoted in the comments (the hand
arithmetic) use the precision of the digits quoted, e.g. ``rel=1e-5`` for
six significant figures.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from pneumpc.errors import PneumpcConfigError
from pneumpc.models import (
    arx_simulate,
    arx_step,
    power_bound_for_peak,
    pump_mass_flow,
    pump_power,
)
from pneumpc.params import DEFAULT_PARAMS, POWER_MAX_W, ARXParams, PumpParams

REL = 1e-12  # same polynomial, different summation order: a few ulp
W_MAX = 155.53466373319108  # W, calibrated p_max (docs/assumptions.md A14)


def mA_star(n, P):  # SPEC 2.6, pump A flow, normalised
    return (-1.74e-22 + 2.34e-8 * n + 8.82e-8 * n**2 + 1.04e-21 * P - 1.04e-21 * P**2
            + 2.57e-8 * n * P + 5.66e-9 * n**2 * P - 5.76e-8 * n * P**2 - 4.57e-8 * n**2 * P**2)


def mB_star(n, P):  # SPEC 2.6, pump B flow, normalised
    return (-4.06e-24 + 5.78e-8 * n + 5.00e-8 * n**2 + 2.75e-23 * P - 3.10e-23 * P**2
            - 8.80e-9 * n * P - 5.77e-9 * n**2 * P - 2.25e-8 * n * P**2 - 1.52e-8 * n**2 * P**2)


def pA_star(n, P):  # SPEC 2.6, pump A power, normalised
    return (-1.77e-24 + 0.42 * n - 0.11 * n**2 + 2.40e-23 * P + 5.96e-24 * P**2
            + 1.86 * n * P - 0.48 * n**2 * P - 0.52 * n * P**2 - 0.36 * n**2 * P**2)


def pB_star(n, P):  # SPEC 2.6, pump B power, normalised
    return (-5.88e-22 + 0.26 * n + 0.07 * n**2 + 3.80e-21 * P - 1.43e-21 * P**2
            + 2.52 * n * P - 1.61 * n**2 * P - 1.38 * n * P**2 + 0.75 * n**2 * P**2)


# --------------------------------------------------------------------------
# flow and power by hand
# --------------------------------------------------------------------------


def test_zero_speed_is_exactly_zero_flow_and_p_min_power():
    # decisions D-F1: at n <= n_min the residue terms (~1e-22) are not flow
    for pump in ("A", "B"):
        for p in (101325.0, 200e3, 450e3):
            assert pump_mass_flow(0.0, p, pump) == 0.0
            assert pump_power(0.0, p, pump) == 0.0  # p_min = 0 W


def test_pump_a_mid_speed_by_hand():
    # n* = 2150/4700 = 0.457447 ; P* = (200e3 - 101325)/(500e3 - 101325) = 98675/398675 = 0.247507
    n, P = 2150 / 4700, (200e3 - 101325) / (500e3 - 101325)
    # mA* = 3.01637e-8 ; mdot = mA* * (500e3 - 101325)/100 = 3.01637e-8 * 3986.75 = 1.20255e-4 kg/s
    flow = mA_star(n, P) * (500e3 - 101325) / 100
    assert flow == pytest.approx(1.20255e-4, rel=1e-5)
    assert pump_mass_flow(2150.0, 200e3, "A") == pytest.approx(flow, rel=REL)
    # pA* = 0.335654 ; p = 0.335654 * (155.5348 - 0) + 0 = 52.2058 W
    power = pA_star(n, P) * (155.53466373319108 - 0.0) + 0.0
    assert power == pytest.approx(52.2058, rel=1e-5)
    assert pump_power(2150.0, 200e3, "A") == pytest.approx(power, rel=REL)


def test_pump_b_full_speed_by_hand():
    # running speed 4300 RPM: n* = 4300/4700 = 0.914894 ; P* = (400e3 - 101325)/398675 = 0.749169
    n, P = 4300 / 4700, (400e3 - 101325) / 398675
    # mB* = 6.63883e-8 ; mdot = 6.63883e-8 * 3986.75 = 2.64673e-4 kg/s
    flow = mB_star(n, P) * 398675 / 100
    assert flow == pytest.approx(2.64673e-4, rel=1e-5)
    assert pump_mass_flow(4300.0, 400e3, "B") == pytest.approx(flow, rel=REL)
    # pB* = 0.657830 ; p = 0.657830 * 155.5348 = 102.315 W
    power = pB_star(n, P) * 155.53466373319108
    assert power == pytest.approx(102.315, rel=1e-5)
    assert pump_power(4300.0, 400e3, "B") == pytest.approx(power, rel=REL)


def test_pump_a_full_speed_at_atmosphere_and_n_max():
    # 4300 RPM into atmosphere: P* = 0, so only the n terms remain:
    # mA* = 2.34e-8 * 0.914894 + 8.82e-8 * 0.914894^2 (+ -1.74e-22) = 2.14085e-8 + 7.38263e-8 = 9.52349e-8
    # mdot = 9.52349e-8 * 3986.75 = 3.79677e-4 kg/s
    n = 4300 / 4700
    flow = (2.34e-8 * n + 8.82e-8 * n**2 - 1.74e-22) * 3986.75
    assert flow == pytest.approx(3.79677e-4, rel=1e-5)
    assert pump_mass_flow(4300.0, 101325.0, "A") == pytest.approx(flow, rel=REL)
    # at n_max (n* = 1), P* = 1: mA* = sum of all coefficients
    # = (2.34 + 8.82 + 2.57 + 0.566 - 5.76 - 4.57) e-8 = 3.966e-8 (the ~1e-21 terms cancel)
    s = (-1.74e-22 + 2.34e-8 + 8.82e-8 + 1.04e-21 - 1.04e-21 + 2.57e-8 + 5.66e-9 - 5.76e-8 - 4.57e-8)
    assert s == pytest.approx(3.966e-8, rel=1e-9)
    assert pump_mass_flow(4700.0, 500e3, "A") == pytest.approx(s * 3986.75, rel=REL)
    # pA*(1, 1) = 0.42 - 0.11 + 1.86 - 0.48 - 0.52 - 0.36 = 0.81 -> 0.81 * 155.5348 = 125.983 W
    assert pump_power(4700.0, 500e3, "A") == pytest.approx(0.81 * W_MAX, rel=1e-12)


def test_flow_clamped_at_zero_above_the_polynomial_root():
    # pump A at 4300 RPM and 700 kPa: P* = 1.5016; the polynomial is negative there
    n, P = 4300 / 4700, (700e3 - 101325) / 398675
    assert mA_star(n, P) < 0
    assert pump_mass_flow(4300.0, 700e3, "A") == 0.0


def test_parameter_object_and_unknown_pump():
    pp = PumpParams(n_max=4300.0, P_max=400e3, p_max=152.8)
    # n* = 2150/4300 = 0.5 ; P* = (200e3 - 101325)/(400e3 - 101325) = 98675/298675
    n, P = 0.5, 98675 / 298675
    assert pump_mass_flow(2150.0, 200e3, pp) == pytest.approx(mA_star(n, P) * 298675 / 100, rel=REL)
    assert pump_power(2150.0, 200e3, pp) == pytest.approx(pA_star(n, P) * 152.8, rel=REL)
    with pytest.raises(PneumpcConfigError, match="'C'"):
        pump_mass_flow(100.0, 2e5, "C")
    with pytest.raises(PneumpcConfigError, match="pump"):
        pump_power(100.0, 2e5, 1)


speeds = st.floats(min_value=-200.0, max_value=4700.0, allow_nan=False)
outlet = st.floats(min_value=50e3, max_value=800e3, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(n=speeds, p=outlet, pump=st.sampled_from(["A", "B"]))
def test_flow_never_negative(n, p, pump):
    # includes small negative speeds from ARX undershoot (-2 RPM for A, -134 RPM for B)
    f = pump_mass_flow(n, p, pump)
    assert f >= 0.0
    if n <= 0.0:
        assert f == 0.0
        assert pump_power(n, p, pump) == 0.0


def test_scalar_list_array_identical_and_broadcast():
    n = [0.0, -3.0, 1000.0, 2150.0, 4300.0]
    p = [101325.0, 150e3, 200e3, 300e3, 450e3]
    for fn in (pump_mass_flow, pump_power):
        for pump in ("A", "B"):
            arr = fn(np.array(n), np.array(p), pump)
            np.testing.assert_array_equal(arr, fn(n, p, pump))
            sc = [fn(a, b, pump) for a, b in zip(n, p)]
            assert all(isinstance(x, float) for x in sc)
            np.testing.assert_array_equal(arr, sc)
            grid = fn(np.array(n)[:, None], np.array(p)[None, :], pump)
            assert grid.shape == (5, 5)
            assert grid[3, 4] == fn(n[3], p[4], pump)
            assert fn(4300.0, p, pump).shape == (5,)


# --------------------------------------------------------------------------
# power bound (SPEC 2.6)
# --------------------------------------------------------------------------


def _peak(pump: str) -> float:
    """True peak power over 0-4300 RPM, 101.325-450 kPa: dense grid, then Nelder-Mead.

    The optimiser works on (n/4300, (P - 101325)/348675) in [0, 1]^2 so both axes
    are scaled alike; points outside the box are clipped onto it.
    """
    def power(x):
        x = np.clip(x, 0.0, 1.0)
        return pump_power(4300.0 * x[0], 101325.0 + 348675.0 * x[1], pump)

    g = np.linspace(0.0, 1.0, 101)
    w = power(np.array(np.meshgrid(g, g, indexing="ij")))
    i, j = np.unravel_index(np.argmax(w), w.shape)
    res = minimize(lambda x: -power(x), x0=[g[i], g[j]], method="Nelder-Mead",
                   options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 4000})
    return max(-float(res.fun), float(w.max()))


def test_power_bound_gives_pump_a_130_W():
    bound = power_bound_for_peak(DEFAULT_PARAMS.pumps.A)
    # the stored default is the result of this function (1e-6: allow library-version
    # rounding of a 401 x 401 grid maximum; the actual difference is 0)
    assert POWER_MAX_W == pytest.approx(bound, rel=1e-6)
    assert DEFAULT_PARAMS.pumps.A.p_max == POWER_MAX_W
    assert DEFAULT_PARAMS.pumps.B.p_max == POWER_MAX_W
    # pump A's true peak (at 4300 RPM, ~435 kPa) is 130 W. 2e-6: the 401-point grid of
    # power_bound_for_peak misses the exact maximum by 9e-7 relative (decisions D-F11).
    assert _peak("A") == pytest.approx(130.0, rel=2e-6)


def test_pump_b_then_peaks_near_100_W():
    # SPEC 2.6: measured ~100 W; the brief's check band is +-3 W (model reads 102.3 W)
    assert _peak("B") == pytest.approx(100.0, abs=3.0)


def test_power_bound_is_linear_in_peak():
    # p = p* p_max for p_min = 0, so p_max scales with the requested peak
    pa = DEFAULT_PARAMS.pumps.A
    assert power_bound_for_peak(pa, peak_W=65.0) == pytest.approx(0.5 * POWER_MAX_W, rel=1e-12)
    # SPEC 2.6 quotes p_max = 152.8 W for n_max = 4300 RPM and 155.5 W for 4700 RPM
    # (4 significant figures, hence abs=0.05 W); both hold with P_max = 500 kPa
    assert power_bound_for_peak(PumpParams(n_max=4300.0)) == pytest.approx(152.8, abs=0.05)
    assert power_bound_for_peak(PumpParams(n_max=4700.0)) == pytest.approx(155.5, abs=0.05)


# --------------------------------------------------------------------------
# motor ARX (SPEC 2.6)
# --------------------------------------------------------------------------

ARX_A = (1.7770, -0.7913, 0.0143)
ARX_B = (1.7790, -0.7994, 0.0204)


def test_arx_step_by_hand():
    a = np.array([1.7770, -0.7913])
    b = np.array([0.0143])
    # from rest, setpoint 4300 from k = 0 on: n[0] = n[1] = 0 (delay 2), then
    # n[2] = 0.0143 * 4300 = 61.49
    # n[3] = 1.7770 * 61.49 + 0.0143 * 4300 = 109.26773 + 61.49 = 170.75773
    # n[4] = 1.7770 * 170.75773 - 0.7913 * 61.49 + 61.49 = 303.43649 - 48.65704 + 61.49 = 316.26945
    u_hist = np.array([4300.0, 4300.0, 4300.0])  # u[k], u[k-1], u[k-2]
    n2 = arx_step(np.array([0.0, 0.0]), u_hist, a, b, 2)
    assert n2 == pytest.approx(61.49, rel=REL)
    n3 = arx_step(np.array([61.49, 0.0]), u_hist, a, b, 2)
    assert n3 == pytest.approx(170.75773, rel=REL)
    n4 = arx_step(np.array([170.75773, 61.49]), u_hist, a, b, 2)
    assert n4 == pytest.approx(1.7770 * 170.75773 - 0.7913 * 61.49 + 61.49, rel=REL)
    assert n4 == pytest.approx(316.26945, rel=1e-7)
    # the delay: only u[k-2] counts; u[k], u[k-1] do not
    assert arx_step(np.zeros(2), np.array([4300.0, 4300.0, 0.0]), a, b, 2) == 0.0
    # pump B first step: 0.0204 * 4300 = 87.72
    assert arx_step(np.zeros(2), u_hist, np.array(ARX_B[:2]), np.array([0.0204]), 2) == pytest.approx(
        87.72, rel=REL
    )


def _transcribed(u, coeffs, n0, u0):
    """SPEC 2.6 difference equation, plain Python: n[k] = a1 n[k-1] + a2 n[k-2] + b0 u[k-2]."""
    a1, a2, b0 = coeffs
    n = {-1: n0[0], -2: n0[1]}
    uu = {-1: u0[0], -2: u0[1]}
    out = []
    for k, uk in enumerate(u):
        uu[k] = uk
        n[k] = a1 * n[k - 1] + a2 * n[k - 2] + b0 * uu[k - 2]
        out.append(n[k])
    return np.array(out)


@pytest.mark.parametrize("pump,coeffs", [("A", ARX_A), ("B", ARX_B)])
def test_arx_simulate_against_transcription(pump, coeffs):
    rng = np.random.default_rng(3)
    u = 4300.0 * rng.integers(0, 2, size=120)
    n0 = (3500.0, 3300.0)  # n[-1], n[-2]: spinning up
    u0 = (4300.0, 0.0)  # u[-1], u[-2]
    arx = DEFAULT_PARAMS.pumps.by_name(pump).arx
    got = arx_simulate(u, arx, n0=n0, u0=u0)
    # lfilter vs the loop: same recursion, rounding grows with |poles| < 1 only; 1e-9 RPM
    np.testing.assert_allclose(got, _transcribed(u, coeffs, n0, u0), rtol=0, atol=1e-9)
    # a third past input (u[-3]) is outside the model's reach and must not change anything
    got3 = arx_simulate(u, arx, n0=n0, u0=(4300.0, 0.0, 4300.0))
    np.testing.assert_allclose(got3, got, rtol=0, atol=1e-9)
    # the compiled single step reproduces the simulation too
    a, b = np.array(arx.a), np.array(arx.b)
    nh = [n0[0], n0[1]]
    uh = [u0[0], u0[1]]
    for k in range(len(u)):
        uh.insert(0, u[k])
        nk = arx_step(np.array(nh[:2]), np.array(uh[:3]), a, b, arx.delay)
        assert nk == pytest.approx(got[k], abs=1e-9)
        nh.insert(0, nk)


@pytest.mark.parametrize("pump", ["A", "B"])
def test_arx_unit_dc_gain_and_spin_up(pump):
    arx = DEFAULT_PARAMS.pumps.by_name(pump).arx
    # A: 0.0143 / (1 - 1.7770 + 0.7913) = 0.0143 / 0.0143 = 1 ; B: 0.0204 / 0.0204 = 1.
    # 1e-9: 1 - sum(a) cancels ~2 digits, leaving ~1e-14 rounding error
    assert arx.dc_gain == pytest.approx(1.0, rel=1e-9)
    n = arx_simulate(np.full(3000, 4300.0), arx)
    # poles |z| = sqrt(0.7913) = 0.89 (A), sqrt(0.7994) = 0.89 (B): 0.89^3000 ~ 0
    assert n[-1] == pytest.approx(4300.0, rel=1e-9)
    # 95 % of 4300 RPM within 0.5 s = 50 samples from rest (measured: sample 34 for A, 21 for B)
    first = int(np.argmax(n >= 0.95 * 4300.0))
    assert n[first] >= 0.95 * 4300.0
    assert first <= 50


def test_arx_switch_off_undershoots_and_pump_stays_at_zero():
    # the underdamped ARX undershoots after switch-off (D-F1): speeds go slightly negative,
    # yet the pump neither flows nor draws power there.
    for pump in ("A", "B"):
        arx = DEFAULT_PARAMS.pumps.by_name(pump).arx
        n = arx_simulate(np.r_[np.full(100, 4300.0), np.zeros(100)], arx)
        assert n.min() < 0.0
        neg = n[n < 0]
        assert np.all(pump_mass_flow(neg, 200e3, pump) == 0.0)
        assert np.all(pump_power(neg, 200e3, pump) == 0.0)


def test_arx_params_dc_gain_general():
    # n[k] = 0.5 n[k-1] + 0.25 u[k-1] : gain 0.25 / 0.5 = 0.5
    m = ARXParams(a=(0.5,), b=(0.25,), delay=1)
    assert m.dc_gain == pytest.approx(0.5, rel=1e-15)
    # n[0] = 0.25 * u[-1] = 0.25 * 8 = 2 ; n[1] = 0.5*2 + 0.25*4 = 2 ; n[2] = 1 + 0 = 1
    np.testing.assert_allclose(arx_simulate([4.0, 0.0, 0.0], m, n0=[0.0], u0=[8.0]), [2.0, 2.0, 1.0])
