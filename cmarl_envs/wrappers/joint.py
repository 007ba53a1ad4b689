"""``JointAgentEnv``: one Gymnasium env over a cooperative PettingZoo parallel env.

The joint view is what Gymnasium's vector envs, SB3-style learners and value
decomposition need: every agent's observation stacked, the global state, every agent's
action mask, one team reward, and episode-level ``terminated`` / ``truncated``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from cmarl_envs.core.checks import check_seed
from cmarl_envs.core.engine import EPISODE_KEY, episode_stats
from cmarl_envs.core.vector import joint_action_space, joint_observation_space


class JointAgentEnv(gym.Env):
    """The joint-agent Gymnasium view of a ParallelEnv with a fixed agent set.

    Observation ``Dict(obs=[n, obs_dim], state=[state_dim], action_mask=[n, A])``, action
    ``MultiDiscrete([A] * n)`` (or ``Box(-1, 1, (n, d))``), reward the team reward.
    Works on any ParallelEnv whose agents share one flat ``Box`` observation space (or
    PettingZoo's masked ``Dict(observation, action_mask)``) and one action space; masks are
    read from ``infos[agent]["action_mask"]`` or the observation, and the state from
    ``state()`` (the agents' observations concatenated when the env has none).
    Agents that leave early are zero-padded with all actions allowed.

    ``info`` of a step: ``context_id``, ``individual_reward`` ``[n]`` and, at the episode's
    end, ``cmarl_episode`` (the ``cmarl_episode_<stat>`` entries of the agents' infos, as
    ``{stat: value}``) and the episode's ``context``. Gymnasium's and SB3's ``episode`` key is
    left to their own statistics wrappers.

    :param env: the parallel env.
    """

    def __init__(self, env: ParallelEnv) -> None:
        self.env = env
        self.agents = list(env.possible_agents)
        first = self.agents[0]
        obs_space = env.observation_space(first)
        self._masked_obs = isinstance(obs_space, spaces.Dict) and "observation" in obs_space.spaces
        flat = obs_space["observation"] if self._masked_obs else obs_space
        act = env.action_space(first)
        for a in self.agents:
            if env.action_space(a) != act or env.observation_space(a) != obs_space:
                raise ValueError(f"JointAgentEnv needs one shared space for every agent; {a!r} differs from {first!r}")
        if not isinstance(flat, spaces.Box) or len(flat.shape) != 1:
            raise ValueError(f"JointAgentEnv needs flat Box observations, got {flat}")
        if isinstance(act, spaces.Discrete):
            self.n_actions: int | None = int(act.n)
            continuous = None
        elif isinstance(act, spaces.Box):
            self.n_actions, continuous = None, tuple(act.shape)
        else:
            raise ValueError(f"JointAgentEnv needs Discrete or Box actions, got {act}")
        self._act = act
        self.n_agents, self.obs_dim = len(self.agents), int(flat.shape[0])
        state_space = getattr(env, "state_space", None)
        self._has_state = state_space is not None
        self.state_dim = int(np.prod(state_space.shape)) if self._has_state else self.n_agents * self.obs_dim
        self.observation_space = joint_observation_space(self.n_agents, self.obs_dim, self.state_dim, self.n_actions)
        self.action_space = joint_action_space(self.n_agents, self.n_actions if self.n_actions else 0, continuous)
        self.metadata = dict(getattr(env, "metadata", {}))
        self.render_mode = getattr(env, "render_mode", None)
        self._last: dict[str, Any] = {}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """Reset the parallel env; ``info`` carries the new ``context`` where the env has one.

        :raises TypeError: for a seed that is not None or an integer >= 0 (numpy integers are integers).
        """
        seed = check_seed("seed", seed)
        super().reset(seed=seed)
        obs, infos = self.env.reset(seed=seed, options=options)
        info = self._context_info()
        return self._joint(obs, infos), info

    def step(self, action: NDArray[Any]) -> tuple[dict[str, NDArray[Any]], float, bool, bool, dict[str, Any]]:
        """Give agent ``i`` action ``action[i]``; return the team reward and episode ends.

        :raises ValueError: for an action whose shape is not the action space's (``[n]``, or
            ``[n, d]`` when continuous) or whose dtype is not integer (real when continuous);
            the parallel env then checks each agent's value.
        """
        action = self._check_action(action)
        live = self.env.agents
        actions = {a: self._agent_action(action, i) for i, a in enumerate(self.agents) if a in live}
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        reward = float(next(iter(rewards.values()))) if rewards else 0.0
        terminated = bool(terms) and all(terms.values())
        truncated = not terminated and bool(truncs) and all(truncs.values())
        first = infos.get(self.agents[0], {})
        info: dict[str, Any] = {}
        if hasattr(self.env, "context_id"):
            info["context_id"] = self.env.context_id
        for key in ("individual_reward", "masked_action_replaced"):
            if key in first:
                info[key] = np.array([infos.get(a, {}).get(key, 0) for a in self.agents])
        if "context_phase_index" in first:
            info["context_phase_index"] = first["context_phase_index"]
        stats = episode_stats(first)
        if (terminated or truncated) and stats:
            info[EPISODE_KEY] = stats
            info.update(self._context_info())
        return self._joint(obs, infos), reward, terminated, truncated, info

    def _check_action(self, action: Any) -> NDArray[Any]:
        """The joint action as an array of the action space's shape, or a ``ValueError`` (as ``make_vec``'s)."""
        array = np.asarray(action)
        want = self.action_space.shape
        if array.shape != want:
            raise ValueError(f"actions have shape {array.shape}, expected {want}")
        if self.n_actions is not None and array.dtype.kind not in "iu":
            raise ValueError(f"discrete actions must be integers, got dtype {array.dtype}")
        if self.n_actions is None and array.dtype.kind not in "iuf":
            raise ValueError(f"continuous actions must be real numbers, got dtype {array.dtype}")
        return array

    def _agent_action(self, action: NDArray[Any], i: int) -> Any:
        if self.n_actions is not None:
            return int(action[i])  # exact (checked integer dtype); the parallel env checks the range
        return action[i].astype(np.float32)

    def _joint(self, obs: dict[str, Any], infos: dict[str, dict[str, Any]]) -> dict[str, NDArray[Any]]:
        stacked = np.zeros((self.n_agents, self.obs_dim), np.float32)
        masks = np.ones((self.n_agents, self.n_actions or 0), np.int8)
        for i, a in enumerate(self.agents):
            if a not in obs:
                continue
            o = obs[a]
            stacked[i] = o["observation"] if self._masked_obs else o
            if self.n_actions is None:
                continue
            if "action_mask" in infos.get(a, {}):
                masks[i] = infos[a]["action_mask"]
            elif self._masked_obs:
                masks[i] = o["action_mask"]
        state = np.asarray(self.env.state(), np.float32).reshape(-1) if self._has_state else stacked.reshape(-1)
        out = {"obs": stacked, "state": state}
        if self.n_actions is not None:
            out["action_mask"] = masks
        return out

    def _context_info(self) -> dict[str, Any]:
        if not hasattr(self.env, "context"):
            return {}
        info = {"context": self.env.context}
        if hasattr(self.env, "context_id"):
            info["context_id"] = self.env.context_id
        return info

    def render(self) -> Any:
        """The parallel env's frame."""
        return self.env.render()

    def close(self) -> None:
        """Close the parallel env."""
        self.env.close()
