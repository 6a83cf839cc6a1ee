"""Controllers: DVMPC3P (DPC) and DVMPC3V (VC), their solvers and the VC supervisor (SPEC 5).

* :class:`DVMPCConfig` -- horizon, weights and solver (frozen, validated);
  :func:`preset` gives the published PTest/VTest settings (SPEC 6.2).
* :class:`DVMPC3P`, :class:`DVMPC3V` -- ``reset()``, ``step(meas, window)``,
  ``last_solve``.
* :data:`SOLVERS` -- ``"bnb"`` (compiled branch and bound, default),
  ``"exhaustive"`` (NumPy reference), ``"oracle"`` (scalar, tests only).
* :class:`TankSupervisor` -- VC pre-charge and the 150/200 kPa hysteresis.
* Baselines (SPEC 14, docs/baselines.md), same protocol, either circuit:
  :class:`SlidingModeController` (:class:`SMCConfig`) and
  :class:`PIDPWMController` (:class:`PIDConfig`); the conventional MPC of
  SPEC 19, :class:`MPCController` (:class:`MPCConfig`, needs ``osqp``).

See docs/controllers.md.
"""

from pneumpc.control.config import PTESTS, VTESTS, DVMPCConfig, preset
from pneumpc.control.dvmpc import DVMPC3P, DVMPC3V, DVMPCController, SolveInfo
from pneumpc.control.solvers import SOLVERS, HorizonProblem, Solver, SolverResult
from pneumpc.control.supervisor import TankSupervisor
from pneumpc.control.pid import PIDConfig, PIDPWMController
from pneumpc.control.smc import SMCConfig, SlidingModeController
from pneumpc.control.mpc import MPCConfig, MPCController

__all__ = [
    "DVMPCConfig", "preset", "PTESTS", "VTESTS",
    "DVMPC3P", "DVMPC3V", "DVMPCController", "SolveInfo",
    "SOLVERS", "HorizonProblem", "Solver", "SolverResult",
    "TankSupervisor",
    "SMCConfig", "SlidingModeController", "PIDConfig", "PIDPWMController",
    "MPCConfig", "MPCController",
]
