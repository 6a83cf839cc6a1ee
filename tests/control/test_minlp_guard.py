"""Guard of the CasADi transcription (pneumpc.bench.minlp, DESIGN 4): its cost of a one-hot
sequence equals the compiled rollout's, on the default reading (the controller's model of
the registry experiments), the 0.2 one (breakaway friction) and the literal one, so the MINLP benchmark solves the
controller's problem and cannot drift again (it once charged pump power while the motor
coasted, D-P7, and lacked the breakaway friction rule, D-V2)."""

from __future__ import annotations

import numpy as np
import pytest

from pneumpc.control import layout as L
from pneumpc.control.predict_nb import acceleration_at, rollout_nb
from pneumpc.experiments.build import make_parts
from pneumpc.experiments.config import apply_overrides
from pneumpc.experiments.registry import get_experiment
from pneumpc.params import DEFAULT_PARAMS

from .problems import random_problem

ca = pytest.importorskip("casadi")
minlp = pytest.importorskip("pneumpc.bench.minlp")


def _reading_mp(circuit, variant=None):
    cfg = get_experiment("PTest5" if circuit == L.DPC else "VTest6")
    if variant is not None:
        cfg = apply_overrides(cfg, {"variant": variant})
    _, ctrl, _, _ = make_parts(cfg)
    return ctrl.mp


READINGS = {"default": _reading_mp, "rig-0.2": lambda c: _reading_mp(c, "rig-0.2"),
            "literal": lambda c: L.model_array(DEFAULT_PARAMS),
            "substeps": lambda c: L.model_array(DEFAULT_PARAMS, substeps=3,
                                                friction_rule="breakaway")}


@pytest.mark.parametrize("reading", list(READINGS))
@pytest.mark.parametrize("circuit", [L.DPC, L.VC])
def test_casadi_cost_of_a_one_hot_sequence_equals_rollout_nb(circuit, reading):
    mp = READINGS[reading](circuit)
    if reading == "rig-0.2":
        assert mp[L.M_FRULE] != 0.0        # the 0.2 reading uses the breakaway rule (D-V2)
    rng = np.random.default_rng(11 + 7 * circuit + len(reading))
    nm, nd = 3, 2
    fns = {}
    checked = 0
    for _ in range(8):
        prob = random_problem(rng, circuit, nm, nd)
        # creeping and coasting states, where the two drifts showed
        prob.x0[L.X_V] = rng.choice([prob.x0[L.X_V], 0.3 * mp[L.M_VSTICK], 0.0])
        prob.x0[L.X_ACC] = acceleration_at(prob.x0[L.X_PA], prob.x0[L.X_PB], prob.x0[L.X_Y],
                                           prob.x0[L.X_V], mp)
        d = prob.committed.size
        if d not in fns:
            fns[d] = minlp.cost_function(circuit, nm, nd, d, mp)
        J, pack = fns[d]
        traj = np.empty((d + nm * nd + 1, L.X_SIZE))
        for seq in rng.integers(0, 5, (6, nm)).astype(np.int64):
            c_nb = rollout_nb(prob.x0, prob.committed, prob.committed_sp, seq, nd, prob.yd,
                              prob.wabs, prob.wE, circuit, mp, L.MODE_TABLE, traj)
            c_ca = float(J(minlp.onehot(seq), pack(prob)))
            assert c_ca == pytest.approx(c_nb, rel=1e-9, abs=1e-15), (reading, seq, c_ca, c_nb)
            checked += 1
    assert checked == 48


def test_the_guard_sees_a_pump_charged_while_coasting():
    """The guard can fail: a prediction that charges pump power with the pump off differs
    (DPC, M1 after a pump-on history, energy weight on the pump only)."""
    mp = _reading_mp(L.DPC)
    rng = np.random.default_rng(3)
    prob = random_problem(rng, L.DPC, 2, 3, d=0, weights=(0.0, 0.0, 1.0, 0.0))
    J, pack = minlp.cost_function(L.DPC, 2, 3, 0, mp)
    traj = np.empty((2 * 3 + 1, L.X_SIZE))
    seq = np.array([0, 0], dtype=np.int64)                 # M1, M1: both pumps off
    c_nb = rollout_nb(prob.x0, prob.committed, prob.committed_sp, seq, 3, prob.yd, prob.wabs,
                      prob.wE, L.DPC, mp, L.MODE_TABLE, traj)
    e = traj[1:, L.X_Y] - prob.yd
    assert c_nb == pytest.approx(float(np.sum(e * e)), rel=1e-12)   # no energy: pumps off
    assert float(J(minlp.onehot(seq), pack(prob))) == pytest.approx(c_nb, rel=1e-9)
