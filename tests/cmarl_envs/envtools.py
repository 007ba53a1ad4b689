"""Test helpers: which tasks exist, and rollouts with fixed actions."""

from __future__ import annotations

import gymnasium
import numpy as np

import cmarl_envs

TASK_NAMES = [name for name in cmarl_envs.list_envs() if cmarl_envs.is_available(name)]
PHYSICS_TASKS = [name for name in cmarl_envs.list_envs("physics") if name in TASK_NAMES]


def legal(mask: np.ndarray | None, action):
    """``action`` where ``mask`` allows it (or there is none), else allowed action ``action % n_allowed``.

    The identity on tasks whose masks are all ones; a fixed, mask-respecting stand-in on
    tasks that forbid actions (skirmish), whose envs reject masked actions.
    """
    if mask is None or mask[action]:
        return action
    allowed = np.flatnonzero(mask)
    return int(allowed[int(action) % len(allowed)])


def legal_joint(masks: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """:func:`legal` over ``[..., n]`` actions and their ``[..., n, A]`` masks."""
    flat_m, flat_a = masks.reshape(-1, masks.shape[-1]), actions.reshape(-1)
    return np.array([legal(m, a) for m, a in zip(flat_m, flat_a)]).reshape(actions.shape)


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


class MaskedSampling:
    """A ParallelEnv view that makes each action :func:`legal` under the last published mask.

    PettingZoo's ``parallel_seed_test`` samples ``action_space(agent).sample()`` without a
    mask; on a task that rejects masked actions it runs through this view instead.
    """

    def __init__(self, env) -> None:
        self.env = env
        self._masks: dict = {}

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self._masks = {a: info["action_mask"] for a, info in infos.items()}
        return obs, infos

    def step(self, actions):
        out = self.env.step({a: legal(self._masks[a], int(v)) for a, v in actions.items()})
        self._masks = {a: info["action_mask"] for a, info in out[4].items()}
        return out


class MaskedJointSampling(gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs):
    """The joint view, each joint action made :func:`legal` under the last mask (for ``check_env``)."""

    def __init__(self, env) -> None:
        gymnasium.utils.RecordConstructorArgs.__init__(self)
        gymnasium.Wrapper.__init__(self, env)
        self._mask = None

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._mask = obs["action_mask"]
        return obs, info

    def step(self, action):
        out = self.env.step(legal_joint(self._mask, np.asarray(action)))
        self._mask = out[0]["action_mask"]
        return out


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
