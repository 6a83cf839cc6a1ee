"""Deadline-bounded solving (SPEC 13, controller.time_budget_ms): with a node budget the
branch and bound returns a sequence never worse than the incumbents (previous plan and its
shift), never better than the optimum, a lower bound that does not exceed the optimum, and
the optimum itself whenever it says it proved it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from control.problems import MP, random_problem
from pneumpc.control import layout as L
from pneumpc.control.predict_nb import rollout_nb
from pneumpc.control.solvers import BnBSolver
from pneumpc.errors import PneumpcConfigError
from pneumpc.params import DEFAULT_PARAMS


def _incumbent_cost(prob) -> float:
    traj = np.empty((len(prob.committed) + prob.nm * prob.ndelta + 1, L.X_SIZE))
    return min(rollout_nb(prob.x0, prob.committed, prob.committed_sp, seq, prob.ndelta, prob.yd,
                          prob.wabs, prob.wE, prob.circuit, MP, L.MODE_TABLE, traj)
               for seq in prob.incumbents)


def test_budgeted_search_is_bracketed_by_the_incumbents_and_the_optimum():
    rng = np.random.default_rng(11)
    exact = BnBSolver(MP, DEFAULT_PARAMS)
    stopped = proven = 0
    for trial in range(60):
        circuit = L.DPC if trial % 2 else L.VC
        prob = random_problem(rng, circuit, nm=5, ndelta=2)
        opt = exact.solve(prob)
        assert exact.last_proven and exact.last_bound == opt.cost
        if not math.isfinite(opt.cost):
            continue
        s = BnBSolver(MP, DEFAULT_PARAMS)
        s.max_nodes = int(rng.integers(12, 300))
        r = s.solve(prob)
        tol = 1e-12 * max(1.0, abs(opt.cost))
        assert r.nodes <= s.max_nodes
        assert r.cost <= _incumbent_cost(prob) + tol          # never worse than the old plan
        assert r.cost >= opt.cost - tol                        # never better than the optimum
        assert s.last_bound <= opt.cost + tol                  # a true lower bound
        if s.last_proven:
            proven += 1
            assert r.cost == opt.cost and np.array_equal(r.seq, opt.seq)
        else:
            stopped += 1
    assert stopped > 10 and proven > 0                         # both branches were exercised


def test_unbounded_budget_is_the_exact_search():
    rng = np.random.default_rng(3)
    a, b = BnBSolver(MP, DEFAULT_PARAMS), BnBSolver(MP, DEFAULT_PARAMS)
    b.max_nodes = 10 ** 9
    for _ in range(10):
        prob = random_problem(rng, L.DPC, nm=4, ndelta=2)
        ra, rb = a.solve(prob), b.solve(prob)
        assert ra.cost == rb.cost and np.array_equal(ra.seq, rb.seq) and ra.nodes == rb.nodes
        assert b.last_proven


def test_controller_with_a_budget_records_every_solve():
    from pneumpc.closedloop import simulate_closed_loop
    from pneumpc.experiments.build import make_parts
    from pneumpc.experiments.config import apply_overrides
    from pneumpc.experiments.registry import get_experiment

    cfg = apply_overrides(get_experiment("PTest5"), {"controller.Nm": 6, "controller.Ndelta": 2,
                                                     "controller.time_budget_ms": 0.3})
    plant, ctrl, sup, sp = make_parts(cfg)
    r = simulate_closed_loop(plant, ctrl, sp, n_steps=80, supervisor=sup)
    assert ctrl.node_budget >= 5 * 6 and ctrl.solver.max_nodes == ctrl.node_budget
    solved = r.data["fallback"] == ""
    assert np.all(np.isin(r.data["proven_optimal"][solved], [0.0, 1.0]))
    assert np.all(r.data["solve_gap"][solved] >= 0.0)
    assert np.all(r.data["solve_gap"][solved][r.data["proven_optimal"][solved] == 1.0] == 0.0)


def test_time_budget_validation():
    from pneumpc.control import DVMPCConfig

    base = DVMPCConfig()
    with pytest.raises(PneumpcConfigError, match="time_budget_ms"):
        dataclasses.replace(base, time_budget_ms=-1.0)
    with pytest.raises(PneumpcConfigError, match="solver = 'bnb'"):
        dataclasses.replace(base, time_budget_ms=2.0, solver="exhaustive")
    assert dataclasses.replace(base, time_budget_ms=2).time_budget_ms == 2.0
