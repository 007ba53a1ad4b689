"""A tiny contextual coordination game for the caid_algo tests, following the cmarl env contract.

Two agents, three actions, ``episode_len`` steps. Each episode draws a hidden context
``c`` in {0, 1}; the team earns 1 when the joint action is ``PATTERNS[c]`` (the agents must
take different, context-dependent roles) and 0 otherwise. Each agent observes the context
one-hot (so the task is solvable), the state adds the time fraction. A random policy earns
1/9 per step. Episodes end by truncation (the time limit); with ``terminate_on_success`` a
success also terminates. ``nan_reward`` makes every reward NaN (for the error test).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

PATTERNS = ((0, 1), (1, 0))
N_ACTIONS = 3


class CoordinationGame(ParallelEnv):
    metadata = {"name": "coordination_game_v0", "render_modes": []}

    def __init__(self, episode_len: int = 5, terminate_on_success: bool = False, nan_reward: bool = False) -> None:
        self.possible_agents = ["agent_0", "agent_1"]
        self.agents = list(self.possible_agents)
        self.episode_len, self.terminate_on_success, self.nan_reward = episode_len, terminate_on_success, nan_reward
        self.state_space = spaces.Box(0.0, 1.0, shape=(3,), dtype=np.float32)
        self._obs_space = spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
        self._act_space = spaces.Discrete(N_ACTIONS)
        self.np_random = np.random.default_rng()
        self.c, self.t, self._return = 0, 0, 0.0

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_space

    @property
    def context(self) -> dict[str, int]:
        return {"pattern": self.c}

    @property
    def context_id(self) -> str:
        return f"pattern={self.c}"

    def _obs(self) -> dict[str, np.ndarray]:
        o = np.eye(2, dtype=np.float32)[self.c]
        return {a: o.copy() for a in self.agents}

    def _infos(self) -> dict[str, dict]:
        return {a: {"action_mask": np.ones(N_ACTIONS, np.int8)} for a in self.agents}

    def state(self) -> np.ndarray:
        return np.array([*np.eye(2)[self.c], self.t / self.episode_len], np.float32)

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self.c, self.t, self._return = int(self.np_random.integers(2)), 0, 0.0
        return self._obs(), self._infos()

    def step(self, actions: dict[str, int]):
        joint = (int(actions["agent_0"]), int(actions["agent_1"]))
        success = joint == PATTERNS[self.c]
        r = float("nan") if self.nan_reward else float(success)
        self.t += 1
        self._return += r
        term = bool(success and self.terminate_on_success)
        trunc = (not term) and self.t >= self.episode_len
        obs, infos = self._obs(), self._infos()
        if term or trunc:
            for a in self.agents:
                stats = {"return": self._return, "length": self.t, "success": float(success)}
                infos[a].update({f"cmarl_episode_{k}": v for k, v in stats.items()})  # cmarl's flat layout
        rewards = {a: r for a in self.agents}
        terms = {a: term for a in self.agents}
        truncs = {a: trunc for a in self.agents}
        if term or trunc:
            self.agents = []
        return obs, rewards, terms, truncs, infos
