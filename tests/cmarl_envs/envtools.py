"""Test helpers: which tasks exist, and rollouts with fixed actions."""

from __future__ import annotations

import numpy as np

import cmarl_envs

TASK_NAMES = [name for name in cmarl_envs.list_envs() if cmarl_envs.is_available(name)]
PHYSICS_TASKS = [name for name in cmarl_envs.list_envs("physics") if name in TASK_NAMES]


def rollout(env, actions: np.ndarray, seed: int | None = 0, options: dict | None = None):
    """Step ``env`` with ``actions[t, i]`` for agent i; return stacked obs and rewards."""
    obs, _ = env.reset(seed=seed, options=options)
    observations, rewards = [np.stack([obs[a] for a in env.possible_agents])], []
    for a in actions:
        if not env.agents:
            break
        obs, rew, _, _, _ = env.step({name: a[i] for i, name in enumerate(env.possible_agents) if name in env.agents})
        observations.append(np.stack([obs[n] for n in env.possible_agents]))
        rewards.append(rew[env.possible_agents[0]])
    return np.stack(observations), np.array(rewards)
