"""The PettingZoo parallel env that every cmarl task is: one episode of a batched task.

Subclasses only name their :class:`~cmarl_envs.core.task.BatchedTask` in ``task_class``;
everything else (spaces, contexts, masks, limits, infos, bad-input errors) is here.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from cmarl_envs.core.checks import check_bool, check_options, is_integer, shown
from cmarl_envs.core.context import ContextFeature, Selector, context_space
from cmarl_envs.core.engine import EPISODE_PREFIX, ContextualBatch
from cmarl_envs.core.task import BatchedTask
from cmarl_envs.core.window import Window, open_window, render_modes

#: the keys ``reset(options=...)`` of a parallel env takes.
RESET_OPTIONS = ("context",)
#: keys ``reset`` accepts, ignores and warns about: PettingZoo's ``api_test`` and
#: ``parallel_api_test`` pass ``options={"options": 1}`` to see that ``reset`` takes options.
IGNORED_RESET_OPTIONS = {"options": "PettingZoo's API tests pass it; this env's only option key is 'context'"}


def observation_box(obs_dim: int) -> spaces.Box:
    """The flat float32 observation space of one agent."""
    return spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)


def action_space_of(task: BatchedTask) -> spaces.Space:
    """One agent's action space: ``Discrete(A)``, or ``Box(-1, 1)`` for continuous tasks."""
    if task.continuous_shape is not None:
        return spaces.Box(-1.0, 1.0, shape=task.continuous_shape, dtype=np.float32)
    return spaces.Discrete(task.n_actions)


class CMARLParallelEnv(ParallelEnv):
    """A contextual cooperative task as a PettingZoo ``ParallelEnv``.

    :param context_distribution: ``"train"`` (default) or ``"test"``, disjoint ranges.
    :param contexts: CARL-style ``{id: partial_context}``; missing features are drawn
        from ``context_distribution``.
    :param context_selector: ``"round_robin"``, ``"random"``, ``"static"`` or a callable.
    :param hide_context: agents observe no context (default ``True``).
    :param obs_context_features: features appended to each observation.
    :param permute_agents: shuffle the name-to-entity map each episode (default ``True``).
    :param max_cycles: time limit in steps (the task's default when ``None``).
    :param action_mask_in_obs: observations are ``Dict(observation, action_mask)`` (and the
        mask is then not repeated in the infos).
    :param masked_actions: ``"raise"`` (default): a masked action raises ``ValueError``;
        ``"noop"``: it is replaced by the agent's first legal action (the no-op or stop action
        where the task has one), ``infos[agent]["masked_action_replaced"]`` is 1 for that step
        and the episode statistic ``masked_actions_replaced`` counts them. Tasks without masks
        (physics) accept either.
    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"`` (every ``reset`` and
        ``step`` draws the frame in a window, through pygame or matplotlib, and ``render()``
        returns ``None``; where the process has no display, ``reset`` raises ``RuntimeError``
        and ``metadata["render_modes"]`` leaves ``"human"`` out; :mod:`cmarl_envs.core.window`).
    :param render_context: frames get a caption strip below them with the episode's context
        values (what changed between episodes); default ``False``.
    :param task_kwargs: the task's own arguments.
    """

    task_class: ClassVar[type[BatchedTask]]
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "name": "cmarl", "render_fps": 10}

    def __init__(
        self,
        *,
        context_distribution: str = "train",
        contexts: Mapping[Any, Mapping[str, Any]] | None = None,
        context_selector: Selector = "round_robin",
        hide_context: bool = True,
        obs_context_features: Sequence[str] | None = None,
        permute_agents: bool = True,
        max_cycles: int | None = None,
        action_mask_in_obs: bool = False,
        masked_actions: str = "raise",
        render_mode: str | None = None,
        render_context: bool = False,
        **task_kwargs: Any,
    ) -> None:
        if render_mode not in (None, "rgb_array", "human"):
            raise ValueError(f"render_mode={shown(render_mode)}: expected None, 'rgb_array' or 'human'")
        if not isinstance(render_context, (bool, np.bool_)):
            raise ValueError(f"render_context={render_context!r}: expected True or False")
        action_mask_in_obs = check_bool("action_mask_in_obs", action_mask_in_obs)
        task = self.task_class(num_envs=1, **task_kwargs)
        if action_mask_in_obs and task.continuous_shape is not None:
            raise ValueError("action_mask_in_obs=True needs discrete actions: continuous actions have no mask")
        self.engine = ContextualBatch(
            task,
            context_distribution=context_distribution,
            contexts=contexts,
            context_selector=context_selector,
            hide_context=hide_context,
            obs_context_features=obs_context_features,
            permute_agents=permute_agents,
            max_cycles=max_cycles,
            masked_actions=masked_actions,
        )
        self.task = task
        self.render_mode = render_mode
        # "human" where this process can open a window (PettingZoo's render_test reads it here)
        self.metadata = {**self.metadata, "render_modes": render_modes(list(self.metadata["render_modes"]))}
        self._window: Window | None = None
        self.render_context = bool(render_context)
        self.action_mask_in_obs = action_mask_in_obs
        self.possible_agents = list(self.engine.agent_names)
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.n_agents, self.n_actions = task.n_agents, task.n_actions
        self.obs_dim, self.state_dim = self.engine.obs_dim, task.state_dim
        self.max_cycles = self.engine.max_cycles
        flat = observation_box(self.obs_dim)
        if action_mask_in_obs:
            mask = spaces.Box(0, 1, shape=(task.n_actions,), dtype=np.int8)
            obs_space: spaces.Space = spaces.Dict({"observation": flat, "action_mask": mask})
        else:
            obs_space = flat
        self._observation_spaces = {a: obs_space for a in self.possible_agents}
        self._action_spaces = {a: action_space_of(task) for a in self.possible_agents}
        self.state_space = spaces.Box(-np.inf, np.inf, shape=(task.state_dim,), dtype=np.float32)
        self.context_space = context_space(task.features)
        self._started = False
        self._closed = False

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Space:
        """The observation space of ``agent`` (the same object on every call)."""
        return self._observation_spaces[self._check_name(agent)]

    def action_space(self, agent: str) -> spaces.Space:
        """The action space of ``agent`` (the same object on every call)."""
        return self._action_spaces[self._check_name(agent)]

    def get_context_features(self) -> tuple[ContextFeature, ...]:
        """The task's declared context features."""
        return self.task.features

    @property
    def context(self) -> dict[str, Any]:
        """The ground-truth context of the current episode (JSON-serialisable; a copy)."""
        self._require_reset()
        return copy.deepcopy(self.engine.contexts[0])

    @property
    def context_id(self) -> str:
        """The id of the current episode's context."""
        self._require_reset()
        return self.engine.context_ids[0]

    @property
    def context_phase(self) -> str | None:
        """The name of the in-episode context phase in force (``None`` for tasks without phases);
        the infos carry its index in ``env.context["schedule"]`` as ``context_phase_index``."""
        self._require_reset()
        return self.engine.context_phase(0)

    @property
    def num_steps(self) -> int:
        """Steps taken in the current episode."""
        return int(self.engine.steps[0])

    # ----------------------------------------------------------------- episode
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        """Start an episode; ``options={"context": {...}}`` pins features for it only.

        ``"context"`` is the one option key; it takes any of the features,
        ``agent_to_entity``, and ``env.context`` as it is (its derived ``schedule`` must be
        the one its features give). The key ``"reset_mask"`` belongs to vector envs, which
        remove it before they reset their sub-envs.

        :raises TypeError: for a seed that is not an integer (``1.9``, ``"1"``, ``True``) or
            ``options`` / ``options["context"]`` that are not dicts.
        :raises ValueError: for an option key other than ``"context"`` (a typo such as
            ``"contxt"`` would otherwise give a random context without a word); the key
            ``"options"``, which PettingZoo's ``api_test`` passes to see that ``reset`` takes
            options, is ignored with a ``UserWarning``.
        :raises RuntimeError: after :meth:`close`.
        """
        self._require_open()
        pinned = check_options("options", options, RESET_OPTIONS, IGNORED_RESET_OPTIONS).get("context")
        if self.render_mode == "human" and self._window is None:  # before the episode changes: it may refuse
            self._window = open_window(str(self.metadata.get("name", "cmarl")), self.metadata.get("render_fps", 10))
        self.engine.reset([0], seeds=[seed], pinned=[pinned])
        self._started = True
        self.agents = list(self.possible_agents)
        if self.render_mode == "human":
            self.render()
        return self._observations(), self._infos()

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[dict[str, Any], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]]:
        """Advance one step with an action for every live agent."""
        self._require_open()
        self._require_reset()
        if not self.agents:
            raise RuntimeError("step() called after the episode ended: call reset() first")
        self.engine.step(self._action_array(actions))
        eng = self.engine
        reward = float(eng.reward[0])
        term, trunc = bool(eng.terminated[0]), bool(eng.truncated[0])
        obs, infos = self._observations(), self._infos()
        rewards = {a: reward for a in self.agents}
        terminations = {a: term for a in self.agents}
        truncations = {a: trunc for a in self.agents}
        if term or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def _action_array(self, actions: Mapping[str, Any]) -> NDArray[Any]:
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        for name in actions:
            self._check_name(name)
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action given for live agent(s) {missing}; every live agent must act")
        task = self.task
        if task.continuous_shape is not None:
            out = np.zeros((1, self.n_agents, *task.continuous_shape), np.float32)
            for name, a in actions.items():
                arr = np.asarray(a)
                if arr.dtype.kind not in "iuf":  # strings, complex numbers, bools, objects: never converted
                    box = f"Box(-1, 1, {task.continuous_shape})"
                    raise ValueError(f"{name}: action {shown(a)} is not an array of real numbers in {box}")
                if arr.shape != task.continuous_shape:
                    raise ValueError(f"{name}: action {a!r} has shape {arr.shape}, expected {task.continuous_shape}")
                out[0, self._index[name]] = arr
            return out
        out = np.zeros((1, self.n_agents), np.int64)
        for name, a in actions.items():
            v = a[()] if isinstance(a, np.ndarray) and a.ndim == 0 else a
            if not is_integer(v):
                raise ValueError(f"{name}: action {shown(a)} is not an integer in Discrete({self.n_actions})")
            if not 0 <= v < self.n_actions:  # before the int64 array: 2**63 would overflow it
                raise ValueError(f"{name}: action {int(v)} is outside Discrete({self.n_actions})")
            out[0, self._index[name]] = v
        return out

    def _observations(self) -> dict[str, Any]:
        obs = self.engine.observations()[0]
        if self.action_mask_in_obs:
            masks = self.engine.action_masks()[0]
            return {a: {"observation": obs[i], "action_mask": masks[i]} for i, a in enumerate(self.possible_agents)}
        return {a: obs[i] for i, a in enumerate(self.possible_agents)}

    def _infos(self) -> dict[str, dict[str, Any]]:
        """Per-agent infos: numbers and fixed-shape arrays only, the same keys at every step.

        ``individual_reward``; ``action_mask`` (discrete actions, unless the observation carries
        it); ``context_phase_index`` (tasks with in-episode phases); ``masked_action_replaced``
        (``masked_actions="noop"``); and ``cmarl_episode_<stat>`` for every episode statistic,
        the episode so far (final at its last step).
        """
        eng = self.engine
        individual = eng.individual_rewards()[0]
        masks = eng.action_masks()[0] if self.task.continuous_shape is None and not self.action_mask_in_obs else None
        phase = eng.context_phase_index(0)
        shared: dict[str, Any] = {EPISODE_PREFIX + k: v for k, v in eng.episode_info(0).items()}
        if phase is not None:
            shared["context_phase_index"] = phase
        replaced = eng.replaced[0] if eng.masked_actions == "noop" else None
        infos = {}
        for i, a in enumerate(self.possible_agents):
            info: dict[str, Any] = {"individual_reward": float(individual[i])}
            if masks is not None:
                info["action_mask"] = masks[i]
            if replaced is not None:
                info["masked_action_replaced"] = int(replaced[i])
            info.update(shared)
            infos[a] = info
        return infos

    def state(self) -> NDArray[np.float32]:
        """The global state, a flat float32 array."""
        self._require_reset()
        return self.engine.state()[0]

    def metrics(self) -> dict[str, Any]:
        """Statistics of the current (or just finished) episode."""
        self._require_reset()
        return self.engine.episode_info(0)

    def render(self) -> NDArray[np.uint8] | None:
        """An ``HxWx3`` uint8 frame when ``render_mode="rgb_array"`` (captioned with the context
        when ``render_context=True``); under ``"human"`` the frame goes to the window and the
        result is ``None``."""
        if self.render_mode is None:
            return None
        self._require_reset()
        frame = self.task.render(0, self.engine.entity_labels(0))
        if self.render_context:
            from cmarl_envs.core.render import add_caption, context_lines

            frame = add_caption(frame, context_lines(self.engine.contexts[0], frame.shape[1]), size=12)
        if self.render_mode == "human":
            if self._window is not None:  # None only after close()
                self._window.show(frame)
            return None
        return frame

    def close(self) -> None:
        """Release the simulator; ``reset`` and ``step`` raise afterwards (closing twice is fine)."""
        self._closed = True
        if self._window is not None:
            self._window.close()
            self._window = None
        self.task.close()

    # ------------------------------------------------------------------ checks
    def _check_name(self, agent: str) -> str:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}: this env's agents are {self.possible_agents}")
        return agent

    def _require_open(self) -> None:
        if self._closed:
            raise RuntimeError("this env is closed: build a new one (close() released its simulator)")

    def _require_reset(self) -> None:
        if not self._started:
            raise RuntimeError("call reset() before using the env")


def module_api(env_class: type[CMARLParallelEnv]) -> tuple[Any, Any, Any]:
    """``(parallel_env, env, raw_env)`` for a versioned task module, PettingZoo style."""
    from pettingzoo.utils.conversions import parallel_to_aec, parallel_to_aec_wrapper

    def parallel_env(**kwargs: Any) -> CMARLParallelEnv:
        return env_class(**kwargs)

    def env(**kwargs: Any) -> Any:
        return parallel_to_aec(env_class(**kwargs))

    def raw_env(**kwargs: Any) -> Any:
        return parallel_to_aec_wrapper(env_class(**kwargs))

    for f, what in ((parallel_env, "ParallelEnv"), (env, "AEC env (order-enforcing)"), (raw_env, "unwrapped AEC env")):
        f.__doc__ = f"{env_class.metadata['name']} as a {what}; see :class:`{env_class.__name__}`."
    return parallel_env, env, raw_env
