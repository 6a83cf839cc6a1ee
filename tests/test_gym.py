"""Gymnasium environments (SPEC 13): registered ids, check_env, and the env stepped with the
DVMPC's choices reproduces simulate_closed_loop sample for sample."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import pneumpc.gym  # noqa: E402,F401  (registers the envs)
from pneumpc.closedloop import simulate_closed_loop  # noqa: E402
from pneumpc.experiments.build import make_parts  # noqa: E402
from pneumpc.experiments.registry import get_experiment  # noqa: E402


@pytest.mark.parametrize("env_id", ["pneumpc/DPC-v0", "pneumpc/VC-v0"])
def test_check_env_passes(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    obs2, r, term, trunc, info = env.step(1)
    assert np.isfinite(r) and info["mode"] == 2 and not term


@pytest.mark.parametrize("name,env_id", [("PTest5-Nm5", "pneumpc/DPC-v0"), ("VTest6", "pneumpc/VC-v0")])
def test_env_stepped_with_the_dvmpc_choices_reproduces_the_closed_loop(name, env_id):
    cfg = get_experiment(name)
    plant, ctrl, sup, sp = make_parts(cfg)
    n = 120
    ref = simulate_closed_loop(plant, ctrl, sp, n_steps=n, supervisor=sup)
    env = gym.make(env_id, experiment=name).unwrapped
    obs, info = env.reset()
    assert info["precharge_s"] == ref.init_time_s
    assert obs[0] == ref.data["y_m"][0] and obs[1] == ref.data["pa_Pa"][0]
    ys, pas, pumps = [], [], []
    for k in range(n - 1):
        obs, r, term, trunc, info = env.step(int(ref.data["mode"][k]) - 1)
        ys.append(obs[0])
        pas.append(obs[1])
        pumps.append(int(info["pump_on"]))
    assert np.array_equal(np.array(ys), ref.data["y_m"][1:])
    assert np.array_equal(np.array(pas), ref.data["pa_Pa"][1:])
    assert np.array_equal(np.array(pumps), ref.data["pump_on"][:-1])
    assert np.any(ref.data["mode"] != 1)


def test_random_trajectory_is_seeded():
    env = gym.make("pneumpc/DPC-v0", trajectory="random", duration_s=3.0).unwrapped
    env.reset(seed=11)
    a = env.loop.windows[:, 0].copy()
    env.reset(seed=11)
    assert np.array_equal(a, env.loop.windows[:, 0])
    env.reset(seed=12)
    assert not np.array_equal(a, env.loop.windows[:, 0])
    with pytest.raises(ValueError, match="Discrete"):
        env.step(7)


def test_one_plant_and_agent_across_episodes_and_no_silent_nan():
    import dataclasses
    import math

    from pneumpc.errors import SimulationError

    env = gym.make("pneumpc/VC-v0").unwrapped
    plant, agent = env.plant, env.agent
    o1, i1 = env.reset()
    env.step(1)
    o2, i2 = env.reset()                       # a second episode: same objects, same start
    assert env.plant is plant and env.agent is agent
    assert np.array_equal(o1, o2) and i1 == i2
    env.meas = dataclasses.replace(env.meas, pa=math.nan)
    with pytest.raises(SimulationError, match=r"non-finite observation \(pa\)"):
        env._obs()
