"""The vectorised (NumPy) and compiled (numba) predictions equal the scalar
transcription of SPEC 5.2 / 5.3 (:mod:`pneumpc.control.oracle`).

All three call the same component kernels and evaluate every expression in
the same order, so they agree to the last bit in practice; the tolerance
asked for is 1e-12 relative (plus 1e-12 absolute scaled to each column's
magnitude, for values that should be ~0).
"""

from __future__ import annotations

import numpy as np
import pytest

from pneumpc.control import layout as L
from pneumpc.control.oracle import COMPARED, oracle_acceleration, oracle_rollout
from pneumpc.control.predict_nb import rollout_nb
from pneumpc.control.predict_np import rollout_np
from pneumpc.params import DEFAULT_PARAMS

from .problems import MP, random_problem

CASES = [(c, nm, nd) for c in (L.DPC, L.VC) for nm, nd in ((1, 6), (2, 3), (3, 2), (3, 3), (4, 3))]


@pytest.mark.parametrize("circuit,nm,nd", CASES)
def test_compiled_and_vectorised_equal_scalar_transcription(circuit, nm, nd):
    rng = np.random.default_rng(1000 * circuit + 10 * nm + nd)
    for _ in range(6):
        prob = random_problem(rng, circuit, nm, nd)
        seqs = rng.integers(0, 5, (4, nm)).astype(np.int64)
        d = prob.committed.size
        cost_np, traj_np = rollout_np(prob.x0, prob.committed, prob.committed_sp, seqs, nd,
                                      prob.yd, prob.wabs, prob.wE, circuit, MP, keep=True)
        for r in range(seqs.shape[0]):
            traj_nb = np.empty((d + nm * nd + 1, L.X_SIZE))
            cost_nb = rollout_nb(prob.x0, prob.committed, prob.committed_sp, seqs[r], nd, prob.yd,
                                 prob.wabs, prob.wE, circuit, MP, L.MODE_TABLE, traj_nb)
            cost_py, traj_py = oracle_rollout(prob.x0, prob.committed, prob.committed_sp, seqs[r],
                                              nd, prob.yd, prob.wabs, prob.wE, circuit,
                                              DEFAULT_PARAMS)
            cols = list(COMPARED)
            np.testing.assert_allclose(traj_nb[:, cols], traj_py[:, cols], rtol=1e-12, atol=1e-300)
            np.testing.assert_allclose(traj_np[:, r, cols], traj_py[:, cols], rtol=1e-12, atol=1e-300)
            assert cost_nb == pytest.approx(cost_py, rel=1e-12)
            assert cost_np[r] == pytest.approx(cost_py, rel=1e-12)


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
