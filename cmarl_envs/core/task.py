"""The batched task interface: B episodes of one task, stepped as arrays.

A family implements :class:`BatchedTask` once. The bookkeeping that every task shares
(contexts, the agent-name permutation, masks, time limits, episode statistics) lives in
:mod:`cmarl_envs.core.engine`; the PettingZoo env runs the task with B = 1 and the native
vector env with B > 1, so the physics and rewards are written once.

Arrays are in *entity* order: entity ``j`` is the ``j``-th physical agent of the task.
Which agent name controls which entity is decided by the engine and given to the task
as ``self.agent_to_entity`` (``[B, n]``), for tasks whose state or observations list
other agents and should follow the agents' names.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.core.checks import check_int
from cmarl_envs.core.context import ContextFeature


class BatchedTask(ABC):
    """B independent episodes of one task.

    Subclasses set the class attributes, declare ``features``, and implement the
    abstract methods. ``step`` advances every episode and computes the rewards and
    terminations that the getters then return.
    """

    #: snake_case task name, as listed by ``cmarl_envs.list_envs()``.
    name: ClassVar[str]
    #: default time limit in steps.
    default_max_cycles: ClassVar[int] = 100
    render_fps: ClassVar[int] = 10

    n_agents: int
    n_actions: int
    obs_dim: int
    state_dim: int
    features: tuple[ContextFeature, ...]
    #: ``None`` for discrete actions, else the shape of one agent's continuous action.
    continuous_shape: tuple[int, ...] | None = None
    #: the task's estimate of one env's memory in bytes, set by tasks that check their sizes
    #: against the machine's memory before they build (:func:`cmarl_envs.core.memory.check_fits`).
    bytes_per_env: float = 0.0

    def __init__(self, num_envs: int) -> None:
        self.num_envs = check_int("num_envs", num_envs, low=1)

    def bind_agents(self, agent_to_entity: NDArray[np.int64]) -> None:
        """Receive the engine's ``[B, n]`` name-to-entity map (a view, updated in place)."""
        self.agent_to_entity = agent_to_entity
        self._rows = np.arange(self.num_envs)[:, None]
        self._row_starts = self._rows * agent_to_entity.shape[1]  # first flat row of each env

    def by_agent(self, x: NDArray[Any]) -> NDArray[Any]:
        """Reorder an ``[B, n, ...]`` entity-order array into agent-name order."""
        # One flat take: several times cheaper than x[rows, agent_to_entity] at large B.
        B, n = self.agent_to_entity.shape
        flat = (self._row_starts + self.agent_to_entity).ravel()
        return x.reshape(B * n, *x.shape[2:]).take(flat, axis=0).reshape(x.shape)

    @classmethod
    def has_action_mask(cls) -> bool:
        """Whether the task can forbid actions (it overrides :meth:`action_mask`)."""
        return cls.action_mask is not BatchedTask.action_mask

    # ----------------------------------------------------------- required hooks
    @abstractmethod
    def reset_envs(self, env_ids: NDArray[np.int64], contexts: list[dict[str, Any]]) -> None:
        """Put episodes ``env_ids`` in their start state for the given full contexts."""

    @abstractmethod
    def step(self, actions: NDArray[Any]) -> None:
        """Advance every episode one control step; ``actions`` is ``[B, n]`` (entity order)."""

    @abstractmethod
    def observations(self) -> NDArray[np.float32]:
        """``[B, n, obs_dim]`` observations, entity order."""

    @abstractmethod
    def team_reward(self) -> NDArray[np.float64]:
        """``[B]`` team reward of the last step."""

    @abstractmethod
    def terminated(self) -> NDArray[np.bool_]:
        """``[B]`` whether each episode reached success or failure."""

    # ----------------------------------------------------------- optional hooks
    def state(self, observations: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
        """``[B, state_dim]`` global state; by default every agent's observation, by name.

        :param observations: this step's :meth:`observations`, when the caller has them.
        """
        obs = self.observations() if observations is None else observations
        return self.by_agent(obs).reshape(self.num_envs, -1)

    def individual_reward(self) -> NDArray[np.float64]:
        """``[B, n]`` per-agent shaping terms (entity order); by default the team reward."""
        return np.repeat(self.team_reward()[:, None], self.n_agents, axis=1)

    def action_mask(self) -> NDArray[np.int8]:
        """``[B, n, A]`` allowed actions (entity order); by default everything."""
        return np.ones((self.num_envs, self.n_agents, self.n_actions), dtype=np.int8)

    def episode_stats(self, b: int) -> dict[str, Any]:
        """Task statistics of episode ``b`` so far (``infos[agent]["cmarl_episode_<stat>"]``)."""
        return {}

    def sample_context(
        self, rng: np.random.Generator, distribution: str, partial: dict[str, Any]
    ) -> dict[str, Any] | None:
        """Draw feature values jointly (e.g. categorical mixtures), or ``None`` to draw each alone.

        :param rng: the episode's generator.
        :param distribution: ``"train"`` or ``"test"``.
        :param partial: the values already fixed (explicit contexts, pinned features).
        :return: values for some or all features; only those ``partial`` lacks are used, and
            features left out are drawn independently as usual.
        """
        return None

    def schedule(self, context: dict[str, Any]) -> list[dict[str, Any]] | None:
        """In-episode context phases ``[{"name", "start"}]`` (start in steps), or ``None``."""
        return None

    def render(self, b: int, labels: list[str]) -> NDArray[np.uint8]:
        """An ``HxWx3`` frame of episode ``b``; ``labels[j]`` names entity ``j``."""
        raise NotImplementedError(f"{type(self).__name__} does not render")

    def close(self) -> None:
        """Release simulator resources (nothing to release by default)."""
        return None
