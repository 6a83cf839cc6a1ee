"""The plant against values worked out by hand from SPEC formulas (review item T4).

Every expected value is computed here from literal SPEC numbers (SPEC 2.1-2.6),
never by calling the plant; each tolerance says why it is what it is.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneumpc.models import pump_power
from _literal import DPCPlant, VCPlant  # the literal reading (D-WF6)


# SPEC 2.1 / 2.4 / 2.6 defaults, written out
K, R, T = 1.4, 287.0, 293.15
RHO0 = 1.185                       # T0 = T1, so sqrt(T0/T1) = 1
C_CV1 = 2.64e-9                    # CV1 C_choked [m3/(s Pa)]
A_A = math.pi * 0.012**2           # 24 mm bore [m2]
Y_MAX, V_A0 = 0.12, 5e-6
V_TANK = 2.0e-3 + 1e-5             # V_t + V_t0 [m3]
TS = 0.01
PT0 = 300e3
P_ATM = 101325.0


def _cv1_period():
    """VC, carriage at y_max, Pt = 300 kPa, Pa = Pb = P_atm; M2 (CV1 open) commanded
    from t_0, so it is in force during [t_2, t_3) (actuation delay 2). Returns the true
    states at t_2 and t_3."""
    p = VCPlant()
    p.reset(y=Y_MAX, pt=PT0)
    p.step(2)
    p.step(2)
    s2 = p.true_state()
    p.step(2)
    s3 = p.true_state()
    assert p.applied == (2, False)
    return s2, s3


def test_one_cv1_period_from_a_300kpa_tank_matches_the_hand_value():
    s2, s3 = _cv1_period()
    # nothing happened during the two delay periods (all valves closed, carriage held)
    assert (s2["pa"], s2["pb"], s2["pt"]) == (P_ATM, P_ATM, PT0)
    # the carriage is pressed into the stop at y_max: V_a stays A_a y_max + V_a0
    assert s3["y"] == Y_MAX and s3["v"] == 0.0
    V_a = A_A * Y_MAX + V_A0                              # 5.9287e-5 m3
    # r = 101325/300000 = 0.34 (and ~0.40 at the end) < b = 0.5: choked, SPEC 2.4
    mdot = C_CV1 * PT0 * RHO0                             # 9.3852e-4 kg/s
    dpa_hand = K * R * T * mdot / V_a * TS                # SPEC 2.2 with ydot = 0
    dpt_hand = -R * T * mdot / V_TANK * TS                # SPEC 2.3 plant form, n_tank = 1
    assert dpa_hand == pytest.approx(18646, abs=1)
    assert dpt_hand == pytest.approx(-392.8, abs=0.05)
    dpa = s3["pa"] - s2["pa"]
    dpt = s3["pt"] - s2["pt"]
    # the hand values hold the tank at 300 kPa; the plant's Pt falls by 393 Pa (0.13 %)
    # over the period, so its mean choked flow is ~0.065 % lower: 1e-3 covers that gap
    assert dpa == pytest.approx(dpa_hand, rel=1e-3) and dpa < dpa_hand
    assert dpt == pytest.approx(dpt_hand, rel=1e-3) and dpt > dpt_hand
    assert s3["pb"] == P_ATM  # B untouched (rod leak is zero at P_atm)


def test_one_cv1_period_matches_the_exact_exponential_tank_discharge():
    # While choked, mdot = C rho0 Pt, so the isothermal tank decays exponentially,
    # Pt(t) = Pt0 exp(-lam t), lam = R T C rho0 / V_tank, and chamber A receives the
    # same mass: dPa = K (V_tank / V_a) (-dPt). RK4 at 0.5 ms on lam*h = 7e-5 is exact to
    # round-off, so 1e-9 only absorbs floating-point summation.
    s2, s3 = _cv1_period()
    lam = R * T * C_CV1 * RHO0 / V_TANK                   # 0.1309 1/s
    dpt_exact = PT0 * (math.exp(-lam * TS) - 1.0)
    dpa_exact = K * V_TANK / (A_A * Y_MAX + V_A0) * (-dpt_exact)
    assert s3["pt"] - s2["pt"] == pytest.approx(dpt_exact, rel=1e-9)
    assert s3["pa"] - s2["pa"] == pytest.approx(dpa_exact, rel=1e-9)


def test_valve_coil_energies_follow_the_spec_recursion():
    # SPEC 2.5: p[k] = 0.72 p[k-1] + 0.28 P u[k], E = sum p[k] Ts; u[k] is the valve state
    # in force in period k, i.e. the mode commanded two samples earlier (SPEC 3)
    cmds = [2, 2, 2, 1, 1, 4, 4, 3, 2, 5, 5, 5, 1, 1, 1, 2, 3, 4, 5, 1] * 3
    power = {"CV1": 2.88, "CV2": 4.56, "EV1": 2.88, "EV2": 2.64}
    opens = {"CV1": 2, "CV2": 3, "EV1": 4, "EV2": 5}      # SPEC 1.1 mode table
    p = VCPlant()
    p.reset(y=0.06, pt=250e3)
    for m in cmds:
        p.step(m)
    applied = [1, 1] + cmds[:-2]
    e = p.energy()
    for name in power:
        pk, energy = 0.0, 0.0
        for m in applied:
            pk = 0.72 * pk + 0.28 * power[name] * (1.0 if m == opens[name] else 0.0)
            energy += pk * TS
        # 0.28 here vs (1 - 0.72) in the plant: equal to round-off only
        assert e[name] == pytest.approx(energy, rel=1e-12, abs=1e-15), name
    assert e["valve"] == pytest.approx(sum(e[n] for n in power), rel=1e-14)


def test_pump_energy_equals_an_independent_integral_of_the_power_polynomial():
    # VC, valves closed: S_p on for 0.4 s then off for 0.2 s (the spin-down draws no power)
    n_on, n_off = 40, 20
    sp = [True] * n_on + [False] * n_off
    p = VCPlant()
    p.reset(pt=150e3)
    meas, pt = [p.measure()], [p.true_state()["pt"]]
    for s in sp:
        meas.append(p.step(1, s))
        pt.append(p.true_state()["pt"])
    n_plant = np.array([m.n_a for m in meas])
    # motor speed by hand, SPEC 2.6: n[k] = 1.7770 n[k-1] - 0.7913 n[k-2] + 0.0143 u[k-2],
    # u[k] = 4300 while the S_p commanded at t_(k-2) is in force
    u = [0.0, 0.0] + [4300.0 if s else 0.0 for s in sp]
    n = [0.0, 0.0]  # n[-1], n[0]
    for k in range(1, len(sp) + 1):
        n.append(1.7770 * n[-1] - 0.7913 * n[-2] + (0.0143 * u[k - 2] if k >= 2 else 0.0))
    n_hand = np.array(n[1:])
    np.testing.assert_allclose(n_plant, n_hand, rtol=1e-12, atol=1e-9)
    # energy: integrate pump_power over each period with the plant's speed rule (linear
    # between samples) and the tank pressure linear between the sampled true values
    # (Pt rises 5 kPa in all, smoothly: its curvature inside a 10 ms period changes the
    # power by far less than 1e-6); 5-point Gauss-Legendre per period; power clamped
    # at 0 W as the plant does (a driver does not regenerate, decision D-P4), and
    # zero in the periods where the setpoint in force is 0: the coasting motor is not
    # energised (decision D-P7)
    xg, wg = np.polynomial.legendre.leggauss(5)
    tau = 0.5 * (xg + 1.0)
    energy = 0.0
    for k in range(len(sp)):
        if u[k] == 0.0:  # u[k] is the setpoint in force over [t_k, t_k+1)
            continue
        nk = n_hand[k] + (n_hand[k + 1] - n_hand[k]) * tau
        pk = pt[k] + (pt[k + 1] - pt[k]) * tau
        w = np.maximum(np.asarray(pump_power(nk, pk, "A"), dtype=float), 0.0)
        energy += 0.5 * TS * float(np.dot(wg, w))
    e = p.energy()
    assert e["pump_A"] > 5.0 and e["pump_B"] == 0.0
    # the only approximations are the linear Pt between samples and the two quadratures
    # (measured gap 2.1e-6 in all, at most 1.1e-6 relative per period); 1e-5 leaves a
    # margin and still catches the errors that matter: speeds one sample late -1.0 %,
    # speed held over each sample -0.5 %, Pt held at its start value -1.6 % (measured
    # before D-P7), power counted while coasting +50 % and more
    assert e["pump_A"] == pytest.approx(energy, rel=1e-5)
