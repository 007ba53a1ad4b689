"""Bookkeeping shared by every task: contexts, agent permutation, masks, limits, statistics.

:class:`ContextualBatch` wraps a :class:`~cmarl_envs.core.task.BatchedTask` and speaks in
agent-name order. The PettingZoo env drives it with one episode, the native vector env
with many; both therefore reject the same bad input with the same messages.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

from cmarl_envs.core.checks import check_bool, check_optional_int, check_optional_mapping, check_seed, is_integer, shown
from cmarl_envs.core.context import ContextSampler, Selector
from cmarl_envs.core.memory import ENGINE_BYTES_PER_ENV, array_bytes_per_env, check_fits
from cmarl_envs.core.task import BatchedTask

#: keys of ``env.context`` that are not features: the permutation, and the schedule derived from the features.
_DERIVED_CONTEXT_KEYS = ("agent_to_entity", "schedule")
MASKED_ACTION_POLICIES = ("raise", "noop")

EPISODE_KEY = "cmarl_episode"
"""Our episode statistics' key: ``info["cmarl_episode"]`` in the joint view and the vector env
(a dict; Gymnasium's and SB3's ``episode`` key stays theirs)."""
EPISODE_PREFIX = EPISODE_KEY + "_"
"""Per-agent infos carry each statistic flat, ``infos[agent]["cmarl_episode_<stat>"]``."""


def episode_stats(info: Mapping[str, Any]) -> dict[str, Any]:
    """The episode statistics in one agent's (flat) infos, as ``{stat: value}``.

    :param info: ``infos[agent]`` of a cmarl ParallelEnv.
    :return: e.g. ``{"return": ..., "length": ..., "success": ...}``; empty when there are none.
    """
    return {k[len(EPISODE_PREFIX) :]: v for k, v in info.items() if k.startswith(EPISODE_PREFIX)}


class ContextualBatch:
    """B contextual episodes of one task, in agent-name order.

    :param task: the batched task (its ``num_envs`` is B).
    :param context_distribution: ``"train"`` or ``"test"``.
    :param contexts: optional CARL-style ``{id: partial_context}`` set.
    :param context_selector: how ``contexts`` are chosen at each reset.
    :param hide_context: agents observe no context feature (unless ``obs_context_features``).
    :param obs_context_features: features appended to every observation.
    :param permute_agents: shuffle which entity stands behind each agent name per episode.
    :param max_cycles: time limit in steps; reaching it truncates.
    :param masked_actions: what a masked action does: ``"raise"`` (default) rejects it with a
        ``ValueError``; ``"noop"`` replaces it by the agent's first legal action (the no-op or
        stop action where the task has one) and counts it in :attr:`replaced` and the episode's
        ``masked_actions_replaced`` statistic.
    """

    def __init__(
        self,
        task: BatchedTask,
        *,
        context_distribution: str = "train",
        contexts: Mapping[Any, Mapping[str, Any]] | None = None,
        context_selector: Selector = "round_robin",
        hide_context: bool = True,
        obs_context_features: Sequence[str] | None = None,
        permute_agents: bool = True,
        max_cycles: int | None = None,
        masked_actions: str = "raise",
    ) -> None:
        if masked_actions not in MASKED_ACTION_POLICIES:
            raise ValueError(f"masked_actions={masked_actions!r}: expected one of {list(MASKED_ACTION_POLICIES)}")
        self.masked_actions = masked_actions
        self.task = task
        B, n = task.num_envs, task.n_agents
        # Before the per-env samplers and generators (about 2.5 kB each) and the step's arrays.
        shown_at_most = task.obs_dim + sum(f.obs_size for f in task.features)
        self.bytes_per_env = ENGINE_BYTES_PER_ENV + array_bytes_per_env(
            n, shown_at_most, task.state_dim, task.n_actions
        )
        check_fits(B, max(self.bytes_per_env, task.bytes_per_env), f"{n} agents of {task.obs_dim} observations")
        self.num_envs, self.n_agents, self.n_actions = B, n, task.n_actions
        self.agent_names = [f"agent_{i}" for i in range(n)]
        self.features = {f.name: f for f in task.features}
        joint = task.sample_context if type(task).sample_context is not BatchedTask.sample_context else None
        self.samplers = [
            ContextSampler(task.features, context_distribution, contexts, context_selector, joint) for _ in range(B)
        ]
        self.context_distribution = context_distribution
        self.permute_agents = check_bool("permute_agents", permute_agents)
        check_bool("hide_context", hide_context)
        max_cycles = check_optional_int("max_cycles", max_cycles)
        self.max_cycles = task.default_max_cycles if max_cycles is None else max_cycles
        if self.max_cycles < 1:
            raise ValueError(f"max_cycles={max_cycles}: expected a positive number of steps")
        if isinstance(obs_context_features, str) or not (
            obs_context_features is None or isinstance(obs_context_features, Sequence)
        ):
            raise TypeError(
                f"obs_context_features must be None or a list of feature names, got {shown(obs_context_features)}"
            )
        shown_names = (
            obs_context_features if obs_context_features is not None else ([] if hide_context else list(self.features))
        )
        for name in shown_names:
            if not isinstance(name, str) or name not in self.features:
                raise ValueError(
                    f"obs_context_features: unknown feature {name!r}; this task has {sorted(self.features)}"
                )
        self.shown_features = list(shown_names)
        self.obs_dim = task.obs_dim + sum(self.features[f].obs_size for f in self.shown_features)

        self.rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(B)]
        self.agent_to_entity = np.tile(np.arange(n), (B, 1))
        task.bind_agents(self.agent_to_entity)
        self.contexts: list[dict[str, Any]] = [{} for _ in range(B)]
        self.context_ids: list[str] = [""] * B
        self.schedules: list[list[dict[str, Any]] | None] = [None] * B
        self._context_obs = np.zeros((B, n, self.obs_dim - task.obs_dim), np.float32)
        self.steps = np.zeros(B, np.int64)
        self.returns = np.zeros(B, np.float64)
        self.done = np.ones(B, bool)
        self.terminated = np.zeros(B, bool)
        self.truncated = np.zeros(B, bool)
        self.reward = np.zeros(B, np.float64)
        self.replaced = np.zeros((B, n), np.int64)  # masked actions replaced at the last step (noop policy)
        self.replaced_total = np.zeros(B, np.int64)
        self._has_mask = task.has_action_mask()
        self._rows = np.arange(B)[:, None]
        self._agent_cols = np.arange(n)[None, :]
        self._all_allowed = np.ones((B, n, task.n_actions), np.int8)
        self._entity_obs: NDArray[np.float32] | None = None  # this step's task observations

    # -------------------------------------------------------------------- reset
    def reset(
        self,
        env_ids: Sequence[int] | NDArray[np.int64],
        seeds: Sequence[int | None] | None = None,
        pinned: Sequence[Mapping[str, Any] | None] | None = None,
    ) -> None:
        """Start new episodes in ``env_ids``, reseeding those given a seed.

        Every argument is checked before any episode changes: a bad seed or pinned context
        leaves the running episodes as they were.
        """
        env_ids = np.asarray(env_ids, dtype=np.int64)
        seeds = [None] * len(env_ids) if seeds is None else [check_seed("seed", s) for s in seeds]
        pinned = [None] * len(env_ids) if pinned is None else list(pinned)
        for p in pinned:
            check_optional_mapping("options['context']", p)
        # validate pinned contexts before touching any state
        pinned = [self.check_pinned(int(b), p) for b, p in zip(env_ids, pinned)]
        new_contexts = []
        for k, b in enumerate(env_ids):
            if seeds[k] is not None:
                self.rngs[b] = seeding.np_random(seeds[k])[0]
            new_contexts.append(self._draw_context(int(b), pinned[k]))
        self.task.reset_envs(env_ids, new_contexts)
        self._entity_obs = None
        self.steps[env_ids] = 0
        self.returns[env_ids] = 0.0
        self.reward[env_ids] = 0.0
        self.replaced[env_ids] = 0
        self.replaced_total[env_ids] = 0
        self.done[env_ids] = False
        self.terminated[env_ids] = False
        self.truncated[env_ids] = False

    def check_pinned(self, b: int, pinned: Mapping[str, Any] | None) -> dict[str, Any] | None:
        """A pinned context (``reset(options={"context": ...})``) checked, in canonical form.

        It takes any of the task's features, ``agent_to_entity`` (a permutation of the agents)
        and, so that ``env.context`` can be passed back as it is, the keys the engine derives:
        ``schedule`` is accepted when it is exactly the schedule that the context's features
        give (it needs every feature then) and is then dropped, since the features fix it.

        :raises TypeError: for a context that is not a dict.
        :raises ValueError: for an unknown feature, a value out of range, a bad permutation or
            a schedule other than the features' own.
        """
        check_optional_mapping("options['context']", pinned)
        if pinned is None:
            return None
        sampler = self.samplers[b]
        values = sampler.validate({k: v for k, v in pinned.items() if k not in _DERIVED_CONTEXT_KEYS})
        out = dict(values)
        if "agent_to_entity" in pinned:
            out["agent_to_entity"] = self._check_permutation(pinned["agent_to_entity"])
        if "schedule" in pinned:
            self._check_schedule(pinned["schedule"], values)
        return out

    def _check_schedule(self, given: Any, values: Mapping[str, Any]) -> None:
        missing = [name for name in self.features if name not in values]
        if missing:
            raise ValueError(
                f"context 'schedule' = {shown(given)}: the schedule is derived from the context's features, so it "
                f"is accepted only next to all of them (as env.context gives them); missing {missing}. "
                "Leave 'schedule' out to pin some features"
            )
        derived = self.task.schedule(dict(values))
        if derived is None:
            raise ValueError(f"context 'schedule' = {shown(given)}: this task has no in-episode schedule")
        try:
            same = bool(given == derived)
        except Exception:  # an array or another value without a plain equality
            same = False
        if not same:
            raise ValueError(
                f"context 'schedule' = {shown(given)} differs from {derived}, the schedule these features give: "
                "it is derived from them (leave it out, or change the features it comes from)"
            )

    def _draw_context(self, b: int, pinned: Mapping[str, Any] | None) -> dict[str, Any]:
        rng = self.rngs[b]
        pinned = dict(pinned) if pinned is not None else None
        perm = pinned.pop("agent_to_entity", None) if pinned is not None else None
        values, cid = self.samplers[b].next(rng, pinned)
        if perm is not None:
            perm = self._check_permutation(perm)
        elif self.permute_agents:
            perm = rng.permutation(self.n_agents)
        else:
            perm = np.arange(self.n_agents)
        self.agent_to_entity[b] = perm
        context = dict(values)
        context["agent_to_entity"] = perm.tolist()  # Python ints
        schedule = self.task.schedule(values)
        if schedule is not None:
            context["schedule"] = schedule
        self.contexts[b], self.context_ids[b], self.schedules[b] = context, cid, schedule
        self._context_obs[b] = self._context_observation(values, perm)
        return values

    def _check_permutation(self, perm: Any) -> NDArray[np.int64]:
        integers = isinstance(perm, np.ndarray) or (
            isinstance(perm, (list, tuple)) and all(is_integer(j) for j in perm)
        )  # bools and floats are not entity indices
        arr = np.asarray(perm) if integers else np.zeros(0, object)
        if (
            arr.shape != (self.n_agents,)
            or arr.dtype.kind not in "iu"
            or sorted(arr.tolist()) != list(range(self.n_agents))
        ):
            raise ValueError(f"context 'agent_to_entity' = {perm!r}: expected a permutation of range({self.n_agents})")
        return arr.astype(np.int64)

    def _context_observation(self, values: Mapping[str, Any], perm: NDArray[np.int64]) -> NDArray[np.float32]:
        cols = []
        for name in self.shown_features:
            f, v = self.features[name], np.asarray(values[name], np.float32)
            if f.size is None:
                cols.append(np.full((self.n_agents, 1), v, np.float32))
            elif f.per_agent:
                cols.append(v[perm][:, None])
            else:
                cols.append(np.tile(v, (self.n_agents, 1)))
        if not cols:
            return np.zeros((self.n_agents, 0), np.float32)
        return np.concatenate(cols, axis=1)

    # --------------------------------------------------------------------- step
    def step(self, actions: NDArray[Any]) -> None:
        """Advance every episode; ``actions`` is ``[B, n]`` (or ``[B, n, d]``) in name order.

        Episodes already done are stepped too (their results are ignored): a vector env
        resets them right after.
        """
        actions = self.check_actions(actions)
        entity_actions = np.empty_like(actions)
        entity_actions[self._rows, self.agent_to_entity] = actions
        self.task.step(entity_actions)
        self._entity_obs = None
        live = ~self.done
        self.steps += live
        self.reward = np.where(live, self.task.team_reward(), 0.0)
        self.returns += self.reward
        self.terminated = live & self.task.terminated()
        self.truncated = live & ~self.terminated & (self.steps >= self.max_cycles)
        self.done |= self.terminated | self.truncated

    def check_actions(self, actions: NDArray[Any], env_ids: NDArray[np.bool_] | None = None) -> NDArray[Any]:
        """Raise ``ValueError`` naming the agent for an action outside its space, or masked under
        ``masked_actions="raise"``; return the actions, masked ones replaced under ``"noop"``."""
        live = ~self.done if env_ids is None else env_ids
        task = self.task
        if task.continuous_shape is not None:
            want = (self.num_envs, self.n_agents, *task.continuous_shape)
            if actions.shape != want:
                raise ValueError(f"actions have shape {actions.shape}, expected {want}")
            bad = ~(np.isfinite(actions) & (actions >= -1.0) & (actions <= 1.0))
            bad = bad.reshape(self.num_envs, self.n_agents, -1).any(-1) & live[:, None]
            if bad.any():
                b, i = np.argwhere(bad)[0]
                raise ValueError(
                    self._where(b, i)
                    + f"action {actions[b, i].tolist()} is outside Box(-1, 1, {task.continuous_shape})"
                )
            return actions
        if actions.shape != (self.num_envs, self.n_agents):
            raise ValueError(f"actions have shape {actions.shape}, expected {(self.num_envs, self.n_agents)}")
        if actions.dtype.kind not in "iu" and not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(f"discrete actions must be integers, got dtype {actions.dtype}")
        bad = ((actions < 0) | (actions >= self.n_actions)) & live[:, None]
        if bad.any():
            b, i = np.argwhere(bad)[0]
            raise ValueError(self._where(b, i) + f"action {int(actions[b, i])} is outside Discrete({self.n_actions})")
        if not self._has_mask:
            return actions
        masks = self.action_masks()
        safe = np.minimum(np.maximum(actions, 0), self.n_actions - 1)
        allowed = masks[self._rows, self._agent_cols, safe].astype(bool)  # the mask entry of each action
        forbidden = ~allowed & live[:, None]
        if self.masked_actions == "noop":
            self.replaced = forbidden.astype(np.int64)
            if not forbidden.any():
                return actions
            self.replaced_total += self.replaced.sum(axis=1)
            return np.where(forbidden, masks.argmax(axis=2), actions)  # argmax: the first legal action
        if forbidden.any():
            b, i = np.argwhere(forbidden)[0]
            ok = np.flatnonzero(masks[b, i]).tolist()
            raise ValueError(
                self._where(b, i) + f"action {int(actions[b, i])} is masked out; allowed actions are {ok} "
                '(or build the env with masked_actions="noop")'
            )
        return actions

    def _where(self, b: int, i: int) -> str:
        env = f"env {b}, " if self.num_envs > 1 else ""
        return f"{env}{self.agent_names[i]}: "

    # ------------------------------------------------------------------ getters
    def observations(self) -> NDArray[np.float32]:
        """``[B, n, obs_dim]`` observations by agent name, shown context appended."""
        obs = self.task.by_agent(self._task_observations())
        if self._context_obs.shape[2] == 0:
            return obs.astype(np.float32, copy=False)
        return np.concatenate([obs, self._context_obs], axis=2).astype(np.float32, copy=False)

    def _task_observations(self) -> NDArray[np.float32]:
        if self._entity_obs is None:
            self._entity_obs = self.task.observations()
        return self._entity_obs

    def action_masks(self) -> NDArray[np.int8]:
        """``[B, n, A]`` action masks by agent name."""
        if not self._has_mask:
            return self._all_allowed.copy()
        return self.task.by_agent(self.task.action_mask())

    def state(self) -> NDArray[np.float32]:
        """``[B, state_dim]`` global state."""
        return self.task.state(self._task_observations()).astype(np.float32, copy=False)

    def individual_rewards(self) -> NDArray[np.float64]:
        """``[B, n]`` per-agent shaping terms by agent name."""
        return self.task.by_agent(self.task.individual_reward())

    def context_phase_index(self, b: int) -> int | None:
        """Index in ``context["schedule"]`` of the phase in force in episode ``b``, if the task has phases."""
        schedule = self.schedules[b]
        if schedule is None:
            return None
        return max(k for k, phase in enumerate(schedule) if k == 0 or self.steps[b] >= phase["start"])

    def context_phase(self, b: int) -> str | None:
        """Name of the schedule phase in force in episode ``b``, if the task has phases."""
        schedule = self.schedules[b]
        if schedule is None:
            return None
        name = schedule[0]["name"]
        for phase in schedule:
            if self.steps[b] >= phase["start"]:
                name = phase["name"]
        return name

    def entity_labels(self, b: int) -> list[str]:
        """``labels[j]``: the index of the agent name that controls entity ``j``, for rendering."""
        labels = [""] * self.n_agents
        for i, j in enumerate(self.agent_to_entity[b]):
            labels[j] = str(i)
        return labels

    def episode_info(self, b: int) -> dict[str, Any]:
        """The statistics of episode ``b`` so far (final once it is done): return, length, the task's."""
        stats = {"return": float(self.returns[b]), "length": int(self.steps[b])}
        stats.update(self.task.episode_stats(b))
        if self.masked_actions == "noop":
            stats["masked_actions_replaced"] = int(self.replaced_total[b])
        return stats
