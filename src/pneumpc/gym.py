"""Gymnasium environments of the two circuits (SPEC 13): ``pneumpc/DPC-v0``, ``pneumpc/VC-v0``.

``import pneumpc.gym`` registers both. An episode is one tracking run of the
digital twin at Ts = 10 ms, driven by the same sample step as
``pneumpc run`` (:class:`pneumpc.loop.ControlLoop`): the agent takes the
controller's place, the VC tank pre-charge and pump hysteresis stay the
circuit's (done in :meth:`PneumaticEnv.reset`, then S_p each sample).

* **action** -- ``Discrete(5)``: mode ``a + 1`` (M1..M5, SPEC 1.1) at t_k;
* **observation** -- ``Box`` of 7 float64: the measurement at t_k
  ``[y [m], pa [Pa], pb [Pa], pt [Pa] (0 for DPC), n_a [RPM], n_b [RPM]]``
  and the setpoint ``yd(t_k)`` [m] (clipped into the documented bounds);
* **reward** -- ``r_k = -((yd(t_{k+1}) - y(t_{k+1})) / 1 mm)^2 * 1e-2
  - energy_weight * (E(t_{k+1}) - E(t_k)) / 1 J``: tracking error at the
  next sample and the system electrical energy used over the period
  (``energy_weight = 0.1`` by default);
* **episode** -- the standard trajectory of SPEC 6.1 (``trajectory=
  "standard"``, ``n_patterns`` cycloids) or a seeded random staircase of
  setpoints (``"random"``: a new level every 1.5 s, uniform within the stops
  less 10 mm), or a user profile: ``trajectory=`` the path of a CSV
  (``t_s,y_m``) or TOML (``[trajectory]``) file, or an example's name
  (SPEC 17.1, docs/trajectories.md; the episode lasts as long as the
  profile); truncated after the last sample.

``info`` holds the mode and pump switch commanded, the true position and the
energies.
"""

from __future__ import annotations

import math
import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pneumpc.errors import SimulationError
from pneumpc.experiments.build import make_rig, setpoint_of
from pneumpc.loop import ControlLoop, HoldController, n_samples

__all__ = ["PneumaticEnv", "ENV_IDS", "OBS_NAMES"]

ENV_IDS = ("pneumpc/DPC-v0", "pneumpc/VC-v0")
#: the observation's entries, in order (SI units)
OBS_NAMES = ("y", "pa", "pb", "pt", "n_a", "n_b", "yd")
_REFERENCE = {"DPC": "PTest5-Nm5", "VC": "VTest6"}


class PneumaticEnv(gym.Env):
    """One circuit's twin as a Gymnasium environment (see the module docstring).

    Parameters
    ----------
    circuit : {"DPC", "VC"}
    experiment : str, optional
        Registry experiment whose rig parameters and plant options are used
        (default PTest5-Nm5 / VTest6).
    trajectory : {"standard", "random"} or path
        The episode's setpoint; any other string (or a ``Path``) is a
        trajectory file, as ``pneumpc run --trajectory`` (SPEC 17.1).
    n_patterns : int
        Cycloidal patterns of the standard trajectory (2: the 7.5 s test).
    duration_s : float
        Length of a random-trajectory episode [s].
    energy_weight : float
        Weight of the energy term of the reward [1/J].
    """

    metadata = {"render_modes": []}

    def __init__(self, circuit: str = "DPC", experiment: str | None = None,
                 trajectory: Any = "standard", n_patterns: int = 2, duration_s: float = 7.5,
                 energy_weight: float = 0.1) -> None:
        from pneumpc.errors import PneumpcInputError
        from pneumpc.experiments.config import apply_overrides
        from pneumpc.experiments.registry import get_experiment

        if circuit not in ("DPC", "VC"):
            raise PneumpcInputError(f"circuit = {circuit!r} must be 'DPC' or 'VC'")
        if not isinstance(trajectory, (str, os.PathLike)) or trajectory == "":
            raise PneumpcInputError(f"trajectory = {trajectory!r} must be 'standard', 'random' or "
                                    "the path of a trajectory file (CSV t_s,y_m or TOML)")
        cfg = get_experiment(experiment or _REFERENCE[circuit])
        if cfg.circuit != circuit:
            raise PneumpcInputError(f"experiment {cfg.name} is {cfg.circuit}, not {circuit}")
        if trajectory == "standard" and n_patterns != cfg.n_patterns:
            cfg = apply_overrides(cfg, {"n_patterns": n_patterns})
        if trajectory not in ("standard", "random"):  # a user profile (SPEC 17.1)
            cfg = apply_overrides(cfg, {"trajectory.file": os.fspath(trajectory)})
            trajectory = "file"
        self.cfg = cfg
        self.circuit = circuit
        self.trajectory = trajectory
        self.duration_s = float(duration_s)
        self.energy_weight = float(energy_weight)
        self.Ts = float(cfg.params.timing.Ts)
        g = cfg.params.geometry
        lo = np.array([g.y_min - 0.05, 0.0, 0.0, 0.0, -2e4, -2e4, g.y_min - 0.05])
        hi = np.array([g.y_max + 0.05, 2e6, 2e6, 2e6, 2e4, 2e4, g.y_max + 0.05])
        self.observation_space = spaces.Box(lo, hi, dtype=np.float64)
        self.action_space = spaces.Discrete(5)
        self._lo, self._hi = lo, hi
        # one plant, supervisor and agent for every episode (reset() only resets them)
        self.plant, self.supervisor = make_rig(cfg)
        self.agent = HoldController(circuit, self.Ts)     # the agent in the controller's seat
        self.loop: ControlLoop | None = None
        self.meas: Any = None

    # ------------------------------------------------------------------ helpers
    def _setpoint(self) -> tuple[Any, int]:
        if self.trajectory in ("standard", "file"):
            return setpoint_of(self.cfg), self.cfg.n_steps
        g = self.cfg.params.geometry
        n_steps = n_samples(self.duration_s, self.Ts)
        per = int(round(1.5 / self.Ts))
        levels = self.np_random.uniform(g.y_min + 0.01, g.y_max - 0.01,
                                        size=n_steps // per + 2)
        arr = np.repeat(levels, per)[: n_steps + 64]
        return arr, n_steps

    def _obs(self) -> np.ndarray:
        """The observation at t_k (clipped into the bounds).

        Raises
        ------
        SimulationError
            A non-finite reading: the twin has no sensor faults, so a NaN here is a
            broken simulation, never silently an observation of 0.
        """
        m = self.meas
        k = min(self.loop.k, self.loop.n_steps - 1)
        pt = m.pt if self.circuit == "VC" else 0.0
        o = np.array([m.y, m.pa, m.pb, pt, m.n_a, m.n_b, self.loop.windows[k][0]], dtype=np.float64)
        bad = [n for n, v in zip(OBS_NAMES, o) if not math.isfinite(v)]
        if bad:
            raise SimulationError(
                f"non-finite observation ({', '.join(bad)}) at t = {k * self.Ts:g} s of the "
                f"{self.circuit} twin; the episode cannot go on (reset() starts a new one)",
                last_good_state=m)
        return np.clip(o, self._lo, self._hi)

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        plant = self.plant
        setpoint, n_steps = self._setpoint()
        self.loop = ControlLoop(self.agent, setpoint, n_steps=n_steps, Ts=self.Ts,
                                circuit=self.circuit, supervisor=self.supervisor)
        noise_seed = int(self.np_random.integers(2 ** 31)) if seed is not None else self.cfg.seed
        self.meas = plant.reset(seed=noise_seed) if seed is not None else plant.reset()
        self.loop.start()
        self.meas = self.loop.run_precharge(self.meas, plant.step)  # M1, pump on: the circuit's
        self.e0 = plant.energy()
        self._e_prev = self.e0["system"]
        info = {"precharge_s": self.loop.precharge_time_s, "t_s": 0.0}
        return self._obs(), info

    def step(self, action: Any):
        if self.loop is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in Discrete(5) (mode = action + 1)")
        self.agent.next_mode = int(action) + 1
        k = self.loop.k
        cmd = self.loop.decide(self.meas)
        truth = self.plant.true_state()
        self.meas = self.plant.step(cmd.mode, cmd.pump_on)
        e = self.plant.energy()
        k1 = min(k + 1, self.loop.n_steps - 1)
        err_mm = (self.loop.windows[k1][0] - self.meas.y) * 1e3
        de = e["system"] - self._e_prev
        self._e_prev = e["system"]
        reward = -1e-2 * err_mm ** 2 - self.energy_weight * de
        truncated = self.loop.done
        info = {"mode": cmd.mode, "pump_on": cmd.pump_on, "t_s": k * self.Ts,
                "yd_m": cmd.yd, "y_true_m": float(truth["y"]),
                "e_system_J": e["system"] - self.e0["system"], "energy_step_J": de}
        if not math.isfinite(reward):
            reward = -1e6
        return self._obs(), float(reward), False, bool(truncated), info


def _register() -> None:
    for circuit, env_id in zip(("DPC", "VC"), ENV_IDS):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="pneumpc.gym:PneumaticEnv",
                         kwargs={"circuit": circuit})


_register()
