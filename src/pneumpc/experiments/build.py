"""Assemble an experiment's closed loop: plant, controller, VC supervisor, setpoint.

The one place that knows which classes an :class:`ExperimentConfig` maps to:

* plant: :func:`pneumpc.plant.make_plant` (``DPCPlant`` / ``VCPlant``) with
  ``cfg.params`` and ``cfg.plant``; measurement noise seeded with ``cfg.seed``;
* controller (by ``controller.kind``): SMC / PID baselines
  (:class:`pneumpc.control.smc.SlidingModeController`,
  :class:`pneumpc.control.pid.PIDPWMController`, SPEC 14) on either circuit, or
  :class:`pneumpc.control.DVMPC3P` (DPC) or
  :class:`pneumpc.control.DVMPC3V` (VC) with ``cfg.controller`` and
  ``cfg.model_params`` (``cfg.params`` with the ``model.*`` overrides: the
  prediction model and the plant share parameters unless told otherwise,
  never state);
* VC: :class:`pneumpc.control.TankSupervisor` with ``cfg.params.tank``
  (pre-charge, then the 150/200 kPa hysteresis during tracking);
* setpoint (:func:`setpoint_of`): :func:`pneumpc.experiments.trajectory.standard_setpoint`
  with ``cfg.n_patterns`` and ``cfg.idle_s`` (idle gaps, SPEC 9), or the
  user profile of ``trajectory.file`` (:meth:`pneumpc.experiments.profile.Profile.setpoint`,
  SPEC 17.1), previewed by the controllers the same way.

The record has ``cfg.n_steps = duration / Ts + 1`` samples, so it includes
the sample at the end of the last working cycle (t = 7.5 s for the short
tests) and the energy there.
"""

from __future__ import annotations

from typing import Any, Callable

from pneumpc.experiments.config import ExperimentConfig, controller_kind
from pneumpc.experiments.profile import Profile, standard_profile
from pneumpc.experiments.trajectory import standard_setpoint

__all__ = ["build_closed_loop", "make_parts", "make_rig", "setpoint_of", "profile_of"]


def profile_of(cfg: ExperimentConfig) -> Profile:
    """The run's setpoint as a :class:`~pneumpc.experiments.profile.Profile`: the trajectory
    file's, or the standard trajectory's (:func:`~pneumpc.experiments.profile.standard_profile`),
    e.g. to check it against the rig's soft limits (``check_trajectory``) or read its start,
    SPEC 17.1, 17.2."""
    return cfg.profile if cfg.profile is not None else standard_profile(cfg.n_patterns, cfg.idle_s)


def setpoint_of(cfg: ExperimentConfig) -> Callable[[Any], Any]:
    """``yd(t)`` [m] of ``cfg``, vectorised over an array of times [s]: the standard setpoint
    (SPEC 6.1) or the profile of ``trajectory.file`` (SPEC 17.1)."""
    profile = cfg.profile
    if profile is not None:
        return profile.setpoint
    n = cfg.n_patterns
    idle = cfg.idle_s

    def setpoint(t: Any) -> Any:
        return standard_setpoint(t, n, idle)

    return setpoint


def make_rig(cfg: ExperimentConfig) -> tuple[Any, Any]:
    """``(plant, supervisor or None)`` for ``cfg``: the circuit without its controller
    (the Gymnasium environments put an agent in the controller's seat)."""
    from pneumpc.control import TankSupervisor
    from pneumpc.plant import make_plant

    # the closed loop resets the plant without arguments: its noise seed is the plant's
    plant = make_plant(cfg.circuit, cfg.params, cfg.plant, seed=cfg.seed)
    supervisor = TankSupervisor(cfg.params.tank) if cfg.circuit == "VC" else None
    return plant, supervisor


def make_parts(cfg: ExperimentConfig) -> tuple[Any, Any, Any, Callable[[Any], Any]]:
    """``(plant, controller, supervisor or None, setpoint)`` for ``cfg``."""
    from pneumpc.control import DVMPC3P, DVMPC3V

    plant, supervisor = make_rig(cfg)
    kind = controller_kind(cfg.controller)  # the tagged controller choice (SPEC 5, 14)
    if kind == "dvmpc":
        ctrl_cls = DVMPC3P if cfg.circuit == "DPC" else DVMPC3V
        controller = ctrl_cls(cfg.controller, cfg.model_params)  # model.* overrides: controller only
    elif kind == "mpc":  # conventional MPC baseline (SPEC 19, issue 20)
        from pneumpc.control.mpc import MPCController

        controller = MPCController(cfg.controller, cfg.model_params, cfg.circuit)
    else:
        from pneumpc.control.pid import PIDPWMController
        from pneumpc.control.smc import SlidingModeController

        base_cls = SlidingModeController if kind == "smc" else PIDPWMController
        controller = base_cls(cfg.controller, cfg.model_params, cfg.circuit)
    return plant, controller, supervisor, setpoint_of(cfg)


def build_closed_loop(cfg: ExperimentConfig, *, on_sample: Callable[[dict], None] | None = None,
                      on_precharge: Callable[[float, float], None] | None = None) -> Any:
    """Run ``cfg``'s closed loop and return the ``ClosedLoopResult``.

    ``on_precharge(time_s, energy_J)``, if given, is called once for VC as
    soon as the tank pre-charge ends, before the first tracking sample, so
    an interrupted run still knows what the pre-charge cost.
    """
    from pneumpc.closedloop import simulate_closed_loop

    plant, controller, supervisor, setpoint = make_parts(cfg)
    return simulate_closed_loop(plant, controller, setpoint, n_steps=cfg.n_steps,
                                supervisor=supervisor, on_sample=on_sample,
                                on_precharge=on_precharge if supervisor is not None else None)
