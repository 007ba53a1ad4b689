"""Test helpers: which tasks exist, and rollouts with fixed actions."""

from __future__ import annotations

import numpy as np

import cmarl_envs
from cmarl_envs.wrappers import MaskedSamplingJointEnv, MaskedSamplingParallelEnv, legal_action, legal_joint_action

TASK_NAMES = [name for name in cmarl_envs.list_envs() if cmarl_envs.is_available(name)]
PHYSICS_TASKS = [name for name in cmarl_envs.list_envs("physics") if name in TASK_NAMES]


def legal(mask: np.ndarray | None, action):
    """``action`` where ``mask`` allows it (or there is none), else allowed action ``action % n_allowed``.

    The identity on tasks whose masks are all ones; a fixed, mask-respecting stand-in on
    tasks that forbid actions (skirmish), whose envs reject masked actions. The shipped
    :func:`cmarl_envs.wrappers.legal_action`.
    """
    return legal_action(mask, action)


def legal_joint(masks: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """:func:`legal` over ``[..., n]`` actions and their ``[..., n, A]`` masks."""
    return legal_joint_action(masks, actions)


def rollout(env, actions: np.ndarray, seed: int | None = 0, options: dict | None = None):
    """Step ``env`` with ``actions[t, i]`` for agent i (made :func:`legal`); return stacked obs and rewards."""
    obs, infos = env.reset(seed=seed, options=options)
    observations, rewards = [np.stack([obs[a] for a in env.possible_agents])], []
    for a in actions:
        if not env.agents:
            break
        obs, rew, _, _, infos = env.step(
            {
                name: legal(infos[name].get("action_mask"), a[i % len(a)])
                for i, name in enumerate(env.possible_agents)
                if name in env.agents
            }
        )
        observations.append(np.stack([obs[n] for n in env.possible_agents]))
        rewards.append(rew[env.possible_agents[0]])
    return np.stack(observations), np.array(rewards)


MaskedSampling = MaskedSamplingParallelEnv  # the shipped wrappers, under the names the tests used
MaskedJointSampling = MaskedSamplingJointEnv


def has_mask(name: str) -> bool:
    """Whether task ``name`` forbids actions (its random actions must honour the mask)."""
    from cmarl_envs.core.registry import task_module

    return task_module(name).task_class.has_action_mask()


def rejects_continuous(name: str) -> bool:
    """Whether task ``name`` has no continuous-action mode (its constructor rejects it)."""
    try:
        cmarl_envs.make(name, continuous_actions=True)
    except ValueError:
        return True
    return False
