"""Solvers of the DVMPC horizon problem behind one interface (SPEC 5, 9).

Like Soft4PES's ``mpc_enum`` / ``mpc_bnb``: every solver takes the same
:class:`HorizonProblem` and returns the same :class:`SolverResult`, and all
of them return the *same* optimum -- the minimum of the total order

    (cost, mode sequence lexicographically with M1 < M2 < ... < M5)

i.e. the cheapest sequence, exact ties broken toward M1 at the first move,
then at the second move, and so on (SPEC 5.3). Costs are accumulated in
the same order by every solver, so equal sequences have bit-identical costs
and the tie rule is reproducible.

* ``"exhaustive"`` -- :class:`ExhaustiveSolver`, all 5^Nm sequences, each
  predicted by the compiled rollout (:func:`~pneumpc.control.predict_nb.exhaustive_solve_nb`);
  the exact reference (its speed is not a target).
* ``"bnb"`` -- :class:`BnBSolver`, compiled depth-first branch and bound
  over the move tree (:mod:`pneumpc.control.bnb_nb`); the production solver.
* ``"oracle"`` -- :class:`OracleSolver`, the scalar transcription of
  :mod:`pneumpc.control.oracle`; for tests only (slow).
"""

from __future__ import annotations

import abc
import itertools
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from pneumpc.control.layout import M_FRULE, M_NSUB, M_VSTICK, MODE_TABLE
from pneumpc.control.oracle import oracle_solve
from pneumpc.control.bnb_nb import bnb_solve_nb
from pneumpc.control.predict_nb import exhaustive_solve_nb
from pneumpc.params import SystemParams

__all__ = ["HorizonProblem", "SolverResult", "Solver", "ExhaustiveSolver", "BnBSolver",
           "OracleSolver", "SOLVERS", "EXHAUSTIVE_MAX_NM", "BNB_MAX_NM", "ORACLE_MAX_NM"]

#: 5**7 = 78125 candidates, each a full compiled rollout (the reference; seconds per solve)
EXHAUSTIVE_MAX_NM = 7
#: the tree search is exact for any Nm; beyond 12 the worst case (5^12 moves) is unbounded in practice
BNB_MAX_NM = 12
#: the scalar oracle takes ~0.1 s per 100 sequences
ORACLE_MAX_NM = 4


@dataclass(frozen=True)
class HorizonProblem:
    """One DVMPC solve (SPEC 5.1-5.3), everything in arrays.

    Attributes
    ----------
    x0 : ndarray (X_SIZE,)
        Predicted-state vector at t_k (:mod:`pneumpc.control.layout`).
    committed : ndarray of int (d,)
        Mode indices (0..4) already committed for indices 0..d-1.
    committed_sp : ndarray (d+1,)
        VC pump switch (0/1) in force at indices 0..d (commanded at
        t_{k-d}..t_k); ``x0[X_SP]`` equals its first value. Zeros for DPC.
    yd : ndarray (Np,)
        Setpoint at ``t_k + (d + i) Ts``, i = 1..Np [m].
    wabs : ndarray (Np,)
        Weight of ``|e|`` per cost step [m]: ``w_bi (Np-i+1) Ts`` or ``w_i i Ts``.
    wE : ndarray (3,)
        ``w_v, w_p, w_cv`` [m^2/J].
    nm, ndelta : int
        Moves and steps per move.
    circuit : int
        ``layout.DPC`` or ``layout.VC``.
    incumbents : ndarray of int (r, nm)
        Sequences tried first (previous optimum and its shift); may be empty.
    """

    x0: np.ndarray
    committed: np.ndarray
    committed_sp: np.ndarray
    yd: np.ndarray
    wabs: np.ndarray
    wE: np.ndarray
    nm: int
    ndelta: int
    circuit: int
    incumbents: np.ndarray


class SolverResult(NamedTuple):
    """Optimum of a :class:`HorizonProblem`."""

    seq: np.ndarray   #: mode indices 0..4 per move (add 1 for M1..M5)
    cost: float       #: total cost J (inf if no candidate had a finite cost)
    nodes: int        #: moves predicted (Ndelta steps each)


class Solver(abc.ABC):
    """A DVMPC horizon solver: ``solve(problem) -> SolverResult``."""

    name: ClassVar[str]
    max_nm: ClassVar[int]

    def __init__(self, mp: np.ndarray, params: SystemParams) -> None:
        self.mp = mp
        self.params = params

    @abc.abstractmethod
    def solve(self, prob: HorizonProblem) -> SolverResult:
        """Return the optimum of ``prob`` under the (cost, lexicographic) order."""


class ExhaustiveSolver(Solver):
    """All 5^Nm sequences, each predicted by the compiled rollout (the exact reference)."""

    name = "exhaustive"
    max_nm = EXHAUSTIVE_MAX_NM

    def __init__(self, mp: np.ndarray, params: SystemParams) -> None:
        super().__init__(mp, params)
        self._seqs: dict[int, np.ndarray] = {}

    def sequences(self, nm: int) -> np.ndarray:
        """All sequences, shape (5^nm, nm), in lexicographic order (first move slowest)."""
        if nm not in self._seqs:
            self._seqs[nm] = np.array(list(itertools.product(range(5), repeat=nm)),
                                      dtype=np.int64).reshape(-1, nm)
        return self._seqs[nm]

    def solve(self, prob: HorizonProblem) -> SolverResult:
        seq = np.zeros(prob.nm, dtype=np.int64)
        cost, nodes = exhaustive_solve_nb(prob.x0, prob.committed, prob.committed_sp, prob.nm,
                                          prob.ndelta, prob.yd, prob.wabs, prob.wE, prob.circuit,
                                          self.mp, MODE_TABLE, seq)
        return SolverResult(seq, float(cost), int(nodes))


class BnBSolver(Solver):
    """Compiled depth-first branch and bound over the move tree (exact)."""

    name = "bnb"
    max_nm = BNB_MAX_NM

    #: node budget of a deadline-bounded search (0: exact; set by the controller, SPEC 13)
    max_nodes: int = 0

    def solve(self, prob: HorizonProblem) -> SolverResult:
        seq = np.zeros(prob.nm, dtype=np.int64)
        info = np.zeros(2)
        cost, nodes = bnb_solve_nb(prob.x0, prob.committed, prob.committed_sp, prob.nm, prob.ndelta, prob.yd,
                                   prob.wabs, prob.wE, prob.circuit, self.mp, MODE_TABLE,
                                   prob.incumbents, seq, int(self.max_nodes), info)
        self.last_proven = bool(info[0] == 1.0)
        self.last_bound = float(info[1])
        return SolverResult(seq, float(cost), int(nodes))


class OracleSolver(Solver):
    """Scalar SPEC transcription, enumerating every sequence (tests only)."""

    name = "oracle"
    max_nm = ORACLE_MAX_NM

    def solve(self, prob: HorizonProblem) -> SolverResult:
        stick = float(self.mp[M_VSTICK]) if self.mp[M_FRULE] != 0.0 else None
        seq, cost = oracle_solve(prob.x0, prob.committed, prob.committed_sp, prob.nm, prob.ndelta, prob.yd,
                                 prob.wabs, prob.wE, prob.circuit, self.params,
                                 int(self.mp[M_NSUB]), stick)
        return SolverResult(seq, float(cost), 5 ** prob.nm * prob.nm)


SOLVERS: dict[str, type[Solver]] = {
    cls.name: cls for cls in (ExhaustiveSolver, BnBSolver, OracleSolver)
}
