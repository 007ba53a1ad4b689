"""Balance: the fall, the goal, and the reward formula, with scripted policies."""

from __future__ import annotations

import numpy as np
import pytest

import cmarl_envs
from cmarl_envs.core.engine import episode_stats
from cmarl_envs.physics.balance import FALL_REWARD, SHAPING_FACTOR

RIGHT, UP, STAY = 6, 2, 0


def _pinned(**overrides):
    ctx = {
        "package_mass": 5.0,
        "line_length": 0.8,
        "goal_x": 0.0,
        "goal_y": 0.5,
        "line_x": 0.0,
        "package_offset": 0.0,
        "drag": 0.25,
        "agent_force_scale": [1.0] * 4,
    }
    ctx.update(overrides)
    return ctx


def test_line_and_package_fall_when_nobody_holds_them():
    env = cmarl_envs.make("balance", permute_agents=False)
    env.reset(seed=0, options={"context": _pinned(package_offset=0.8)})
    # The agents drive right, out from under the line: nobody supports it any more.
    for _ in range(100):
        _, rew, term, trunc, infos = env.step({a: RIGHT for a in env.agents})
        if term["agent_0"]:
            break
    assert term["agent_0"] and not trunc["agent_0"]
    assert episode_stats(infos["agent_0"])["fell"] and not episode_stats(infos["agent_0"])["success"]
    assert rew["agent_0"] < FALL_REWARD + 1.0  # the fall penalty dominates the last step


def test_agents_that_stay_put_keep_the_package_up():
    env = cmarl_envs.make("balance", permute_agents=False, max_cycles=50)
    env.reset(seed=0, options={"context": _pinned()})
    for _ in range(50):
        _, _, term, trunc, infos = env.step({a: STAY for a in env.agents})
    assert trunc["agent_0"] and not term["agent_0"]
    assert not episode_stats(infos["agent_0"])["fell"]


def test_package_reaching_the_goal_terminates_with_success():
    env = cmarl_envs.make("balance", permute_agents=False, max_cycles=300)
    # Goal straight above the package: lifting the line level brings the package onto it.
    env.reset(seed=0, options={"context": _pinned(goal_y=-0.4)})
    for _ in range(300):
        _, _, term, _, infos = env.step({a: UP for a in env.agents})
        if term["agent_0"]:
            break
    assert term["agent_0"] and episode_stats(infos["agent_0"])["success"]


def test_reward_is_the_shaped_package_goal_distance():
    env = cmarl_envs.make("balance", permute_agents=False, max_cycles=40)
    obs, _ = env.reset(seed=1)
    dist = np.linalg.norm(obs["agent_0"][8:10])  # package - goal
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs, rew, term, trunc, _ = env.step({a: int(rng.integers(9)) for a in env.agents})
        new = np.linalg.norm(obs["agent_0"][8:10])
        fall = FALL_REWARD if env.task._ground[0] else 0.0
        assert rew["agent_0"] == pytest.approx(SHAPING_FACTOR * (dist - new) + fall, abs=1e-4)
        dist = new
        if term["agent_0"] or trunc["agent_0"]:
            break


def test_heavier_package_is_lifted_more_slowly():
    def lifted(mass):
        env = cmarl_envs.make("balance", permute_agents=False)
        env.reset(seed=0, options={"context": _pinned(package_mass=mass)})
        start = env.task.world.pos[0, env.task.PKG, 1]
        for _ in range(15):
            env.step({a: UP for a in env.agents})
        return env.task.world.pos[0, env.task.PKG, 1] - start

    assert lifted(1.0) > lifted(11.0) > 0.0
