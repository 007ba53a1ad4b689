"""A minimal BatchedTask for testing the core: masks and a two-phase schedule."""

from __future__ import annotations

import numpy as np

from cmarl_envs.core.base import CMARLParallelEnv
from cmarl_envs.core.context import ContextFeature
from cmarl_envs.core.task import BatchedTask


class _MaskedLine(BatchedTask):
    """Two agents on a line of cells; action 1 (left) is forbidden at the left wall."""

    name = "masked_line"
    default_max_cycles = 10

    def __init__(self, num_envs: int) -> None:
        super().__init__(num_envs)
        self.n_agents, self.n_actions, self.obs_dim, self.state_dim = 2, 3, 1, 2
        self.features = (
            ContextFeature("start", 0, 0, 4, (0, 2), integer=True),
            ContextFeature("switch", 3, 1, 8, (2, 5), integer=True, unit="steps"),
        )
        self.x = np.zeros((num_envs, 2))

    def reset_envs(self, env_ids, contexts):
        for b, c in zip(env_ids, contexts):
            self.x[b] = c["start"]

    def step(self, actions):
        self.x += np.select([actions == 1, actions == 2], [-1.0, 1.0], 0.0)

    def observations(self):
        return self.x[..., None].astype(np.float32)

    def team_reward(self):
        return self.x.sum(1)

    def terminated(self):
        return (self.x >= 4).all(1)

    def schedule(self, context):
        return [{"name": "morning", "start": 0}, {"name": "evening", "start": int(context["switch"])}]

    def action_mask(self):
        mask = np.ones((self.num_envs, 2, 3), np.int8)
        mask[..., 1] = self.x > 0
        return mask


class MaskedLineEnv(CMARLParallelEnv):
    task_class = _MaskedLine
    metadata = {"render_modes": ["rgb_array"], "name": "masked_line_v0", "render_fps": 10}
