"""Every solver returns the same optimum: the minimum of (cost, mode sequence
lexicographically with M1 first) -- SPEC 5.3 with the tie rule made precise."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pneumpc.control import layout as L
from pneumpc.control.solvers import BnBSolver, ExhaustiveSolver, OracleSolver
from pneumpc.params import DEFAULT_PARAMS

from .problems import MP, random_problem

EXH = ExhaustiveSolver(MP, DEFAULT_PARAMS)
BNB = BnBSolver(MP, DEFAULT_PARAMS)
ORC = OracleSolver(MP, DEFAULT_PARAMS)


def _reference(prob):
    """Every sequence rolled out on its own (compiled rollout, one call each); the optimum by
    the explicit rule: among the exact-minimum costs, the lexicographically smallest sequence."""
    from pneumpc.control.predict_nb import rollout_nb

    seqs = EXH.sequences(prob.nm)
    traj = np.empty((prob.committed.size + prob.nm * prob.ndelta + 1, L.X_SIZE))
    cost = np.array([rollout_nb(prob.x0, prob.committed, prob.committed_sp, s, prob.ndelta,
                                prob.yd, prob.wabs, prob.wE, prob.circuit, MP, L.MODE_TABLE, traj)
                     for s in seqs])
    ties = seqs[cost == cost.min()]
    best = min(tuple(int(v) for v in s) for s in ties)
    return np.array(best), float(cost.min()), len(ties)


@pytest.mark.parametrize("circuit", [L.DPC, L.VC])
@pytest.mark.parametrize("nm,nd", [(1, 6), (2, 3), (3, 2), (3, 3), (4, 3)])
def test_bnb_equals_exhaustive_on_random_problems(circuit, nm, nd):
    rng = np.random.default_rng(77 + 5 * nm + nd + 100 * circuit)
    n = 30 if nm < 4 else 12
    for _ in range(n):
        prob = random_problem(rng, circuit, nm, nd)
        ref_seq, ref_cost, _ = _reference(prob)
        e = EXH.solve(prob)
        b = BNB.solve(prob)
        assert list(e.seq) == list(ref_seq)
        assert list(b.seq) == list(ref_seq), (b, ref_seq, ref_cost)
        assert b.cost == e.cost == ref_cost       # same summation order: bit-identical


@pytest.mark.parametrize("circuit", [L.DPC, L.VC])
def test_oracle_solver_agrees(circuit):
    rng = np.random.default_rng(5 + circuit)
    for _ in range(4):
        prob = random_problem(rng, circuit, 2, 3)
        o, b = ORC.solve(prob), BNB.solve(prob)
        assert list(o.seq) == list(b.seq)
        assert o.cost == pytest.approx(b.cost, rel=1e-12)


def _tie_problem(circuit, nm=3, nd=3, yd_offset=0.0, incumbents=None):
    """At rest with both chambers at atmosphere and no energy weights, M1, M4 and M5
    are indistinguishable (exhausting a chamber at P_atm moves no air: ISO 6358 gives
    exactly 0 at r = 1), so many sequences tie exactly."""
    rng = np.random.default_rng(0)
    prob = random_problem(rng, circuit, nm, nd, d=2, weights=(0.5, 0.0, 0.0, 0.0))
    x0 = np.zeros(L.X_SIZE)
    x0[L.X_PA] = x0[L.X_PB] = DEFAULT_PARAMS.gas.P_atm
    x0[L.X_PT] = 2e5 if circuit == L.VC else 0.0
    x0[L.X_Y] = 0.05
    Np = nm * nd
    return dataclasses.replace(
        prob, x0=x0, committed=np.zeros(2, np.int64), committed_sp=np.zeros(3),
        yd=np.full(Np, 0.05 + yd_offset),
        incumbents=(np.array(incumbents, np.int64).reshape(-1, nm) if incumbents is not None
                    else np.zeros((0, nm), np.int64)),
    )


@pytest.mark.parametrize("circuit", [L.DPC, L.VC])
def test_exact_ties_go_to_m1(circuit):
    # at the setpoint: every sequence of M1/M4/M5 costs exactly 0 -> all-M1 wins
    prob = _tie_problem(circuit, incumbents=[[4, 3, 4], [3, 4, 3]])
    ref_seq, ref_cost, n_ties = _reference(prob)
    assert ref_cost == 0.0 and n_ties >= 27
    for s in (EXH, BNB, ORC):
        r = s.solve(prob)
        assert list(r.seq) == [0, 0, 0], s.name
        assert r.cost == 0.0


@pytest.mark.parametrize("circuit", [L.DPC, L.VC])
def test_exact_ties_lexicographic_beyond_first_move(circuit):
    # setpoint above: the optimum starts with a charge of A; later exhausts of the
    # atmospheric chamber B tie with M1 -> the lexicographically smallest wins even
    # when a tied, larger sequence is offered as incumbent
    prob = _tie_problem(circuit, nm=3, nd=3, yd_offset=0.004)
    ref_seq, ref_cost, n_ties = _reference(prob)
    prob = dataclasses.replace(prob, incumbents=np.array([[4, 4, 4], list(ref_seq)[::-1]]))
    for s in (EXH, BNB):
        r = s.solve(prob)
        assert list(r.seq) == list(ref_seq), (s.name, r.seq, ref_seq, n_ties)
        assert r.cost == ref_cost


def test_bnb_incumbent_does_not_change_the_optimum():
    rng = np.random.default_rng(99)
    for _ in range(40):
        prob = random_problem(rng, int(rng.integers(0, 2)), 3, 3)
        base = BNB.solve(dataclasses.replace(prob, incumbents=np.zeros((0, 3), np.int64)))
        opt = BNB.solve(dataclasses.replace(prob, incumbents=np.stack([base.seq, base.seq])))
        assert list(base.seq) == list(opt.seq) and base.cost == opt.cost
        assert opt.nodes <= base.nodes + 6      # the optimum as incumbent prunes at least as well


def test_bnb_visits_fewer_nodes_than_enumeration():
    rng = np.random.default_rng(3)
    nodes = [BNB.solve(random_problem(rng, L.DPC, 5, 3)).nodes for _ in range(10)]
    full = sum(5 ** k for k in range(1, 6))      # every node of the move tree
    assert np.mean(nodes) < 0.5 * full


def test_bnb_exact_when_some_candidates_cost_inf():
    """Reviewer's counterexample (/tmp/rev/nan.py): DPC, Nm = 3, Ndelta = 2, d = 0,
    w_p = 1e308, coil powers 0. Every candidate that runs a pump overflows to a +inf
    cost; the bound of such a node used to be ``inf - inf = NaN``, which broke the
    cheapest-first sort and the early exit, so bnb returned [0 3 3] (0.027776) instead
    of the exhaustive optimum [3 3 3] (0.026936). Replays the script's random draws
    (seed 5) up to its first mismatch, problem 210."""
    rng = np.random.default_rng(5)
    for _ in range(211):
        circuit = int(rng.integers(0, 2))
        nm, nd = 3, int(rng.integers(1, 3))
        prob = random_problem(rng, circuit, nm, nd, d=0)
        wE = np.zeros(3)
        wE[rng.integers(0, 3)] = rng.choice([1e308, 1e306])
        x0 = prob.x0.copy()
        x0[L.X_PC:L.X_PC + 4] = 0.0
        prob = dataclasses.replace(prob, wE=wE, x0=x0)
    assert (circuit, nd, wE[1]) == (L.DPC, 2, 1e308)
    with np.errstate(over="ignore", invalid="ignore"):
        ref_seq, ref_cost, _ = _reference(prob)
        e = EXH.solve(prob)
    b = BNB.solve(prob)
    assert list(ref_seq) == [3, 3, 3] and ref_cost == pytest.approx(0.02693580861899216, rel=1e-12)
    assert list(e.seq) == list(ref_seq)
    assert list(b.seq) == list(ref_seq)
    assert b.cost == ref_cost
