"""Reference signal controllers for the traffic envs: fixed-time, max-pressure, random.

Each is a policy over a traffic ParallelEnv: build it with the env, then call it with the
observations and infos of each ``reset``/``step``; it returns an action for every live
agent, always one the action mask allows::

    env = cmarl_envs.make("traffic_grid4x4")
    ctrl = MaxPressureController(env)
    obs, infos = env.reset(seed=0)
    while env.agents:
        obs, rew, term, trunc, infos = env.step(ctrl(obs, infos))

They need the env itself, not only the observations: they read the task's signal state
(current green, time in green) and, for max-pressure, the vehicle counts on every
signal's incoming and outgoing lanes from the last step (``env.task``), which the
observations do not carry (outgoing lanes are not observed). The agent-name permutation
is followed (``env.task.agent_to_entity``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray


class _Controller:
    """Shared plumbing: the task behind the env, masks, and agent-name order."""

    def __init__(self, env: Any) -> None:
        base = getattr(env, "unwrapped", env)
        task = getattr(base, "task", None)
        if task is None or not hasattr(task, "green_pressure"):
            raise TypeError(f"{type(self).__name__} needs a traffic env (cmarl_envs traffic_*), got {env!r}")
        self.env, self.task = base, task

    def _masks(self, infos: Mapping[str, Any] | None) -> NDArray[np.int8]:
        """``[n, A]`` masks in entity order."""
        return self.task.action_mask()[0]

    def entity_actions(self, masks: NDArray[np.int8]) -> NDArray[np.int64]:
        """``[n]`` actions in entity order (signal order)."""
        raise NotImplementedError

    def __call__(self, observations: Any = None, infos: Mapping[str, Any] | None = None) -> dict[str, int]:
        """Actions ``{agent: green}`` for every live agent of the env."""
        masks = self._masks(infos)
        actions = self.entity_actions(masks)
        perm = self.task.agent_to_entity[0]
        names = self.env.possible_agents
        live = set(self.env.agents)
        return {names[i]: int(actions[perm[i]]) for i in range(len(names)) if names[i] in live}


class FixedTimeController(_Controller):
    """Cycle through each signal's greens in program order, ``green_time`` seconds each.

    A signal moves to its next green at the first decision at which its current green has
    lasted at least ``green_time`` seconds (so greens last ``green_time`` rounded up to the
    decision grid, yellow excluded; with ``delta_time=5``, ``yellow_time=3``, 30 s gives
    32 s of green and 3 s of yellow). ``green_time`` must be at least the env's
    ``min_green``. All signals start together on their first green (no offsets).

    :param env: a traffic ParallelEnv.
    :param green_time: seconds of each green (default 30).
    """

    def __init__(self, env: Any, green_time: float = 30.0) -> None:
        super().__init__(env)
        if green_time < self.task.min_green:
            raise ValueError(f"green_time={green_time} is shorter than the env's min_green={self.task.min_green}")
        self.green_time = float(green_time)

    def entity_actions(self, masks: NDArray[np.int8]) -> NDArray[np.int64]:
        task = self.task
        done = task.green_elapsed >= self.green_time
        nxt = (task.green + 1) % task.n_greens
        want = np.where(done, nxt, task.green)
        ok = masks[np.arange(len(want)), want].astype(bool)
        return np.where(ok, want, task.green)


class MaxPressureController(_Controller):
    """Each decision, every signal free to switch shows the green of largest pressure.

    The pressure of a green is the sum, over the links it serves, of (vehicles on the
    link's incoming lane - vehicles on its outgoing lane), from the last step's counts
    (Varaiya's max-pressure; ``env.task.green_pressure()``). A signal held by
    ``min_green`` keeps its green; a tie keeps the current green if it is among the best,
    else takes the first.
    """

    def entity_actions(self, masks: NDArray[np.int8]) -> NDArray[np.int64]:
        task = self.task
        pressure = np.where(masks.astype(bool), task.green_pressure(), -np.inf)
        best = pressure.max(1, keepdims=True)
        rows = np.arange(len(task.green))
        keep = pressure[rows, task.green] >= best[:, 0]
        return np.where(keep, task.green, pressure.argmax(1))


class RandomController(_Controller):
    """A uniformly random allowed green for every signal at every decision.

    :param seed: seed of the controller's own generator.
    """

    def __init__(self, env: Any, seed: int | None = None) -> None:
        super().__init__(env)
        self.rng = np.random.default_rng(seed)

    def entity_actions(self, masks: NDArray[np.int8]) -> NDArray[np.int64]:
        # the k-th allowed action, k uniform over the allowed count
        allowed = masks.astype(bool)
        k = (self.rng.random(len(masks)) * allowed.sum(1)).astype(int)
        return (np.cumsum(allowed, 1) > k[:, None]).argmax(1)


__all__ = ["FixedTimeController", "MaxPressureController", "RandomController"]
