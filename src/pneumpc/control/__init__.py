"""Controllers: DVMPC3P (DPC) and DVMPC3V (VC), their solvers and the VC supervisor (SPEC 5).

* :class:`DVMPCConfig` -- horizon, weights and solver (frozen, validated);
  :func:`preset` gives the published PTest/VTest settings (SPEC 6.2).
* :class:`DVMPC3P`, :class:`DVMPC3V` -- ``reset()``, ``step(meas, window)``,
  ``last_solve``.
* :data:`SOLVERS` -- ``"bnb"`` (compiled branch and bound, default),
  ``"exhaustive"`` (NumPy reference), ``"oracle"`` (scalar, tests only).
* :class:`TankSupervisor` -- VC pre-charge and the 150/200 kPa hysteresis.

See docs/controllers.md.
"""

from pneumpc.control.config import PTESTS, VTESTS, DVMPCConfig, preset
from pneumpc.control.dvmpc import DVMPC3P, DVMPC3V, DVMPCController, SolveInfo
from pneumpc.control.solvers import SOLVERS, HorizonProblem, Solver, SolverResult
from pneumpc.control.supervisor import PrechargeResult, TankSupervisor

__all__ = [
    "DVMPCConfig", "preset", "PTESTS", "VTESTS",
    "DVMPC3P", "DVMPC3V", "DVMPCController", "SolveInfo",
    "SOLVERS", "HorizonProblem", "Solver", "SolverResult",
    "TankSupervisor", "PrechargeResult",
]
