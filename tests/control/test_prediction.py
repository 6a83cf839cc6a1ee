"""The compiled (numba) prediction equals the scalar transcription of SPEC 5.2 / 5.3
(:mod:`pneumpc.control.oracle`): the two prediction copies (DESIGN 4).

Both call the same component kernels and evaluate every expression in
the same order, so they agree to the last bit in practice; the tolerance
asked for is 1e-12 relative (plus 1e-12 absolute scaled to each column's
magnitude, for values that should be ~0).
"""

from __future__ import annotations

import numpy as np
import pytest

from pneumpc.control import layout as L
from pneumpc.control.oracle import COMPARED, oracle_acceleration, oracle_rollout
from pneumpc.control.predict_nb import acceleration_at, rollout_nb
from pneumpc.params import DEFAULT_PARAMS

from .problems import MP, random_problem

CASES = [(c, nm, nd) for c in (L.DPC, L.VC) for nm, nd in ((1, 6), (2, 3), (3, 2), (3, 3), (4, 3))]


@pytest.mark.parametrize("circuit,nm,nd", CASES)
def test_compiled_prediction_equals_scalar_transcription(circuit, nm, nd):
    rng = np.random.default_rng(1000 * circuit + 10 * nm + nd)
    for _ in range(6):
        prob = random_problem(rng, circuit, nm, nd)
        seqs = rng.integers(0, 5, (4, nm)).astype(np.int64)
        d = prob.committed.size
        for r in range(seqs.shape[0]):
            traj_nb = np.empty((d + nm * nd + 1, L.X_SIZE))
            cost_nb = rollout_nb(prob.x0, prob.committed, prob.committed_sp, seqs[r], nd, prob.yd,
                                 prob.wabs, prob.wE, circuit, MP, L.MODE_TABLE, traj_nb)
            cost_py, traj_py = oracle_rollout(prob.x0, prob.committed, prob.committed_sp, seqs[r],
                                              nd, prob.yd, prob.wabs, prob.wE, circuit,
                                              DEFAULT_PARAMS)
            cols = list(COMPARED)
            np.testing.assert_allclose(traj_nb[:, cols], traj_py[:, cols], rtol=1e-12, atol=1e-300)
            assert cost_nb == pytest.approx(cost_py, rel=1e-12)


def test_initial_acceleration_matches_oracle():
    rng = np.random.default_rng(7)
    for _ in range(50):
        prob = random_problem(rng, L.DPC, 1, 1)
        x = prob.x0
        assert x[L.X_ACC] == oracle_acceleration(x[L.X_PA], x[L.X_PB], x[L.X_Y], x[L.X_V],
                                                 DEFAULT_PARAMS)


def test_at_rest_at_atmosphere_nothing_moves():
    """Worked by hand: both chambers at P_atm, at rest at y = 0, all valves closed:
    F_p = P_atm (A_a - A_b - A_rod) = 0, static friction balances it, so the
    prediction stays exactly at rest with zero energy."""
    x0 = np.zeros(L.X_SIZE)
    x0[L.X_PA] = x0[L.X_PB] = DEFAULT_PARAMS.gas.P_atm
    traj = np.empty((2 + 6 + 1, L.X_SIZE))
    cost = rollout_nb(x0, np.zeros(2, np.int64), np.zeros(3), np.zeros(3, np.int64), 2,
                      np.zeros(6), np.ones(6), np.ones(3), L.DPC, MP, L.MODE_TABLE, traj)
    assert cost == 0.0
    assert np.all(traj[:, L.X_Y] == 0.0) and np.all(traj[:, L.X_V] == 0.0)
    assert np.all(traj[:, L.X_PA] == DEFAULT_PARAMS.gas.P_atm)


def test_hard_stop_holds_position():
    """Charging B at the retracted stop pushes into the stop: y stays at y_min."""
    x0 = np.zeros(L.X_SIZE)
    x0[L.X_PA] = DEFAULT_PARAMS.gas.P_atm
    x0[L.X_PB] = 3e5
    x0[L.X_PT] = 2e5
    traj = np.empty((9 + 1, L.X_SIZE))
    rollout_nb(x0, np.zeros(0, np.int64), np.zeros(1), np.full(3, 2, np.int64), 3,
               np.zeros(9), np.zeros(9), np.zeros(3), L.VC, MP, L.MODE_TABLE, traj)
    assert np.all(traj[:, L.X_Y] == 0.0)
    assert np.all(traj[:, L.X_V] == 0.0)


def test_dpc_pump_flow_only_while_mode_runs_pump():
    """D-C1, D-P7: after M2 ends the ARX speed lingers, but CV1 is closed: no more air
    into A, and the coasting motor is not energised: no electrical power (E_p == 0)."""
    x0 = np.zeros(L.X_SIZE)
    x0[L.X_PA] = x0[L.X_PB] = 1.5e5
    x0[L.X_Y] = 0.06
    x0[L.X_NA] = x0[L.X_NA + 1] = 4300.0
    x0[L.X_UA:L.X_UA + 2] = 4300.0
    traj = np.empty((3 + 1, L.X_SIZE))
    rollout_nb(x0, np.zeros(0, np.int64), np.zeros(1), np.array([0], np.int64), 3,
               np.zeros(3), np.zeros(3), np.zeros(3), L.DPC, MP, L.MODE_TABLE, traj)
    assert traj[1, L.X_PA] == 1.5e5            # no flow into A under M1
    assert traj[1, L.X_NA] > 4000.0            # the motor is still turning
    assert traj[1, L.X_EP] == 0.0


def test_one_dpc_step_with_m2_worked_by_hand():
    """SPEC 5.2, one step of DVMPC3P with M2 (pump A into chamber A), worked by hand.

    State at j = 0: Pa = Pb = 101325 Pa, y = 0.06 m, v = 0.1 m/s, yddot[-1] = 0,
    n_a = 4300 RPM, n_a[-1] = 4200 RPM, u_a[-1] = u_a[-2] = 4300 RPM, coils off.
    Parameters: SPEC 2.1 defaults, pump A bounds n in [0, 4700] RPM, P in
    [101325, 500000] Pa (the calibrated P_max), power p_max = 155.53466 W.
    """
    import math

    Ts, K, R, T, patm = 0.01, 1.4, 287.0, 293.15, 101325.0
    A_a = math.pi * 0.012 ** 2
    A_b = A_a - math.pi * 0.003175 ** 2
    # step 8 at j = 0: F_p = Pa A_a - Pb A_b - P_atm A_rod = 0 (all at P_atm); v > 0 so
    # F_dp(0.06, 0.1) = -26.60*0.06 + 18.83*0.1 + 746.96*0.06^2 - 1.96*0.06*0.1
    #                   + 1.92*0.1^2 + 0.50 = 3.483496 N;  yddot[0] = (0 - 3.483496) / 1 kg
    acc0 = -(-26.60 * 0.06 + 18.83 * 0.1 + 746.96 * 0.06 ** 2 - 1.96 * 0.006 + 1.92 * 0.01 + 0.50)
    assert acc0 == pytest.approx(-3.483496, abs=1e-12)
    # step 5: n* = 4300/4700, P* = (101325 - 101325)/(500000 - 101325) = 0, so only the
    # n terms of mA* survive; mdot_pA = mA* (P_max - P_min) / 100; M2 opens no exhaust
    ns = 4300.0 / 4700.0
    mA = -1.74e-22 + 2.34e-8 * ns + 8.82e-8 * ns ** 2
    mdot_a = mA * (500000.0 - 101325.0) / 100.0              # = 3.79676e-4 kg/s
    assert mdot_a == pytest.approx(3.79676e-4, rel=1e-5)
    # step 7 (SPEC 2.2): V_a = A_a 0.06 + 5e-6 = 3.21434e-5 m^3,
    # V_b = A_b (0.127 - 0.06) + 5e-6 = 3.31882e-5 m^3
    V_a = A_a * 0.06 + 5e-6
    V_b = A_b * (0.127 - 0.06) + 5e-6
    dpa = (K * R * T * mdot_a - K * A_a * 0.1 * patm) / V_a
    dpb = (K * R * T * 0.0 + K * A_b * 0.1 * patm) / V_b
    # step 1 (Euler), 2, 3 (first step uses the stored yddot[-1] = 0), 4 (ARX, SPEC 2.6)
    pa1 = patm + Ts * dpa                                    # = 113241.56 Pa
    pb1 = patm + Ts * dpb                                    # = 103123.26 Pa
    y1 = 0.06 + Ts * 0.1 + 0.5 * Ts ** 2 * acc0              # = 0.0608258252 m
    v1 = 0.1 + 0.5 * Ts * (acc0 + 0.0)                       # = 0.08258252 m/s
    na1 = 1.7770 * 4300.0 - 0.7913 * 4200.0 + 0.0143 * 4300.0  # u_a[1-2] = u_a[-1]: 4379.13
    assert (y1, v1, na1) == (pytest.approx(0.0608258252, abs=1e-12),
                             pytest.approx(0.08258252, abs=1e-12), pytest.approx(4379.13, abs=1e-9))
    assert (pa1, pb1) == (pytest.approx(113241.56, abs=0.01), pytest.approx(103123.26, abs=0.01))

    x0 = np.zeros(L.X_SIZE)
    x0[L.X_PA] = x0[L.X_PB] = patm
    x0[L.X_Y], x0[L.X_V] = 0.06, 0.1
    x0[L.X_NA], x0[L.X_NA + 1] = 4300.0, 4200.0
    x0[L.X_UA], x0[L.X_UA + 1] = 4300.0, 4300.0
    from pneumpc.control.predict_nb import acceleration_at, advance_nb
    x0[L.X_ACC] = acceleration_at(patm, patm, 0.06, 0.1, MP)
    assert x0[L.X_ACC] == pytest.approx(acc0, rel=1e-12)
    out = np.empty(L.X_SIZE)
    advance_nb(x0, out, 1, L.DPC, MP, L.MODE_TABLE)
    assert out[L.X_PA] == pytest.approx(pa1, rel=1e-12)
    assert out[L.X_PB] == pytest.approx(pb1, rel=1e-12)
    assert out[L.X_Y] == pytest.approx(y1, rel=1e-12)
    assert out[L.X_V] == pytest.approx(v1, rel=1e-12)
    assert out[L.X_NA] == pytest.approx(na1, rel=1e-12)
    assert out[L.X_UA] == 4300.0 and out[L.X_NB] == 0.0
    # step 6: coil filter p = 0.72*0 + 0.28*2.88 W (CV1 of M2), E_v = p Ts
    assert out[L.X_PC] == pytest.approx(0.28 * 2.88, rel=1e-12)
    assert out[L.X_EV] == pytest.approx(0.28 * 2.88 * Ts, rel=1e-12)


def test_vc_pump_switch_turns_on_inside_the_horizon():
    """SPEC 5.2: S_p follows the 150/200 kPa hysteresis inside the prediction. Tank at
    150.5 kPa, pump off, charging A (M2, CV1 from the tank) draws the tank down; at the
    first index whose predicted Pt is below 150 kPa S_p becomes 1, the next step feeds
    the ARX with 4300 RPM, and it stays on (the tank is far below 200 kPa)."""
    x0 = np.zeros(L.X_SIZE)
    x0[L.X_PA] = x0[L.X_PB] = DEFAULT_PARAMS.gas.P_atm
    x0[L.X_PT] = 150.5e3
    x0[L.X_Y] = 0.06
    nd = 9
    traj = np.empty((nd + 1, L.X_SIZE))
    rollout_nb(x0, np.zeros(0, np.int64), np.zeros(1), np.array([1], np.int64), nd,
               np.full(nd, 0.06), np.zeros(nd), np.zeros(3), L.VC, MP, L.MODE_TABLE, traj)
    pt, sp = traj[:, L.X_PT], traj[:, L.X_SP]
    assert np.all(np.diff(pt) < 0)                          # the tank empties into A
    j = int(np.argmax(pt < 150e3))
    assert 1 <= j < nd                                      # crosses inside the horizon
    assert np.all(sp[:j] == 0.0) and np.all(sp[j:] == 1.0)
    assert np.all(traj[:j + 1, L.X_UA] == 0.0)              # u[j-1] recorded at j ...
    assert traj[j + 1, L.X_UA] == 4300.0                    # ... the switch drives the ARX


# prediction forms (DVMPCConfig predict_substeps / friction_rule; docs/fidelity.md): the
# compiled, vectorised and scalar transcriptions agree on them too, and the solvers
# (exhaustive, branch and bound, scalar oracle) return the same optimum
FORMS = [dict(substeps=4, friction_rule="literal", stick_velocity=1e-3),
         dict(substeps=1, friction_rule="breakaway", stick_velocity=5e-3),
         dict(substeps=6, friction_rule="breakaway", stick_velocity=2e-3)]


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("circuit", [L.DPC, L.VC])
def test_prediction_forms_agree_across_transcriptions(form, circuit):
    mp = L.model_array(DEFAULT_PARAMS, **form)
    stick = form["stick_velocity"] if form["friction_rule"] == "breakaway" else None
    rng = np.random.default_rng(31 + circuit + form["substeps"])
    differs = 0
    for _ in range(6):
        prob = random_problem(rng, circuit, 3, 2)
        # some states at creeping speed, where the breakaway rule differs from the literal
        prob.x0[L.X_V] = rng.choice([prob.x0[L.X_V], 0.5 * stick if stick else 1e-4])
        prob.x0[L.X_ACC] = acceleration_at(prob.x0[L.X_PA], prob.x0[L.X_PB], prob.x0[L.X_Y],
                                           prob.x0[L.X_V], mp)
        seqs = rng.integers(0, 5, (3, 3)).astype(np.int64)
        d = prob.committed.size
        for r in range(seqs.shape[0]):
            traj_nb = np.empty((d + 6 + 1, L.X_SIZE))
            cost_nb = rollout_nb(prob.x0, prob.committed, prob.committed_sp, seqs[r], 2, prob.yd,
                                 prob.wabs, prob.wE, circuit, mp, L.MODE_TABLE, traj_nb)
            cost_py, traj_py = oracle_rollout(prob.x0, prob.committed, prob.committed_sp, seqs[r],
                                              2, prob.yd, prob.wabs, prob.wE, circuit,
                                              DEFAULT_PARAMS, form["substeps"], stick)
            cols = list(COMPARED)
            np.testing.assert_allclose(traj_nb[:, cols], traj_py[:, cols], rtol=1e-12, atol=1e-300)
            assert cost_nb == pytest.approx(cost_py, rel=1e-12)
            # the form is in effect: the literal prediction differs
            _, lit = oracle_rollout(prob.x0, prob.committed, prob.committed_sp, seqs[r], 2,
                                    prob.yd, prob.wabs, prob.wE, circuit, DEFAULT_PARAMS)
            differs += not np.array_equal(np.nan_to_num(lit[:, cols]), np.nan_to_num(traj_py[:, cols]))
    assert differs > 0


@pytest.mark.parametrize("circuit", [L.DPC, L.VC])
def test_solvers_agree_with_prediction_forms(circuit):
    from pneumpc.control.solvers import SOLVERS

    mp = L.model_array(DEFAULT_PARAMS, substeps=4, friction_rule="breakaway", stick_velocity=2e-3)
    solvers = {n: SOLVERS[n](mp, DEFAULT_PARAMS) for n in ("exhaustive", "bnb", "oracle")}
    rng = np.random.default_rng(4 + circuit)
    for _ in range(3):
        prob = random_problem(rng, circuit, 2, 3)
        res = {n: s.solve(prob) for n, s in solvers.items()}
        assert list(res["bnb"].seq) == list(res["exhaustive"].seq) == list(res["oracle"].seq)
        assert res["bnb"].cost == res["exhaustive"].cost
        assert res["oracle"].cost == pytest.approx(res["bnb"].cost, rel=1e-12)


def test_literal_forms_are_the_defaults():
    assert np.array_equal(L.model_array(DEFAULT_PARAMS), MP)
    with pytest.raises(Exception, match="friction_rule"):
        L.model_array(DEFAULT_PARAMS, friction_rule="sticky")
