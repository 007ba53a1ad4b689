"""Test helpers: which tasks exist, and rollouts with fixed actions."""

from __future__ import annotations

import importlib

import numpy as np

import cmarl_envs
from cmarl_envs.core.registry import TASKS


def available_tasks() -> list[str]:
    """Task names whose module imports here (a family's simulator may be missing)."""
    names = []
    for name in cmarl_envs.list_envs():
        try:
            importlib.import_module(TASKS[name])
        except ImportError:
            continue
        names.append(name)
    return names


TASK_NAMES = available_tasks()
PHYSICS_TASKS = [n for n in TASK_NAMES if TASKS[n].startswith("cmarl_envs.physics.")]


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
