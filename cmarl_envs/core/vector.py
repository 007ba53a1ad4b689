"""The joint-agent spaces, and a native Gymnasium vector env that steps B episodes at once.

:class:`BatchedJointVectorEnv` runs one :class:`~cmarl_envs.core.task.BatchedTask` of
B episodes in one process, with the same observations as B
:class:`~cmarl_envs.wrappers.JointAgentEnv` views stepped by ``SyncVectorEnv`` and the same
autoreset rule (``NEXT_STEP``): the step after an episode ends resets it and ignores its
action. Registered as each batched task's ``vector_entry_point``.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from cmarl_envs.core.checks import check_int, check_options, check_seed, is_integer, shown
from cmarl_envs.core.engine import EPISODE_KEY, ContextualBatch
from cmarl_envs.core.task import BatchedTask

_ATOMS = (float, int, str, bool, type(None))


def copy_tree(value: Any) -> Any:
    """A deep copy of a context: dicts, lists and tuples of numbers and strings copied as such
    (a fraction of ``copy.deepcopy``'s cost, paid at every episode end), anything else deep-copied."""
    kind = type(value)
    if kind in _ATOMS:
        return value
    if kind is dict:
        return {k: copy_tree(v) for k, v in value.items()}
    if kind is list:  # a per-entity feature or a permutation: mostly atoms, copied without a call each
        return [v if type(v) in _ATOMS else copy_tree(v) for v in value]
    if kind is tuple:
        return tuple(copy_tree(v) for v in value)
    return copy.deepcopy(value)


def joint_observation_space(n_agents: int, obs_dim: int, state_dim: int, n_actions: int | None) -> spaces.Dict:
    """``Dict(obs=[n, obs_dim], state=[state_dim], action_mask=[n, A])`` of the joint view."""
    parts: dict[str, spaces.Space] = {
        "obs": spaces.Box(-np.inf, np.inf, shape=(n_agents, obs_dim), dtype=np.float32),
        "state": spaces.Box(-np.inf, np.inf, shape=(state_dim,), dtype=np.float32),
    }
    if n_actions is not None:
        parts["action_mask"] = spaces.Box(0, 1, shape=(n_agents, n_actions), dtype=np.int8)
    return spaces.Dict(parts)


def joint_action_space(n_agents: int, n_actions: int | None, continuous_shape: tuple[int, ...] | None) -> spaces.Space:
    """``MultiDiscrete([A] * n)``, or ``Box(-1, 1, (n, d))`` for continuous actions."""
    if continuous_shape is not None:
        return spaces.Box(-1.0, 1.0, shape=(n_agents, *continuous_shape), dtype=np.float32)
    return spaces.MultiDiscrete([n_actions] * n_agents)


#: the keys ``reset(options=...)`` of a vector env takes.
VECTOR_RESET_OPTIONS = ("context", "reset_mask")


def reset_mask(options: Mapping[str, Any], num_envs: int, ever_reset: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """``options["reset_mask"]`` (all True when absent), checked: a ``[num_envs]`` bool array that
    leaves no env without its first reset (an env never reset would accept steps from no state).

    :param ever_reset: ``[num_envs]`` whether each env has been reset before.
    :raises ValueError: for another shape or dtype, or a mask that skips an env never reset.
    """
    given = options.get("reset_mask")
    mask = np.ones(num_envs, bool) if given is None else np.asarray(given)
    if mask.dtype != bool or mask.shape != (num_envs,):
        raise ValueError(f"reset_mask must be a bool array of shape ({num_envs},), got {shown(given)}")
    never = np.flatnonzero(~mask & ~ever_reset)
    if never.size:
        listed = never[:10].tolist() + (["..."] if never.size > 10 else [])
        raise ValueError(
            f"reset_mask={shown(given)} leaves env(s) {listed} without a first reset: the first reset() "
            "must reset every env (no reset_mask, or one that is True there)"
        )
    return mask


def check_usable(closed: bool, started: bool = True) -> None:
    """Refuse a call on a closed vector env, and a step before its first reset (``started`` False).

    :raises RuntimeError: saying what to do instead.
    """
    if closed:
        raise RuntimeError("this vector env is closed: build a new one")
    if not started:
        raise RuntimeError("call reset() before step()")


def reset_arguments(
    seed: Any, options: Any, num_envs: int, ever_reset: NDArray[np.bool_]
) -> tuple[NDArray[np.bool_], list[int | None], Any]:
    """``reset``'s arguments checked, before any env resets: which envs reset, each env's seed, the pinned context.

    :return: the ``[num_envs]`` mask (:func:`reset_mask`), the seeds (:func:`reset_seeds`) and
        ``options["context"]`` (None when absent; the engine checks it).
    """
    options = check_options("options", options, VECTOR_RESET_OPTIONS)
    mask = reset_mask(options, num_envs, ever_reset)
    return mask, reset_seeds(seed, num_envs), options.get("context")


def reset_seeds(seed: Any, num_envs: int) -> list[int | None]:
    """The ``num_envs`` seeds of ``reset(seed=...)``: env ``i`` gets ``seed + i``; None, or a list of one per env.

    :raises TypeError, ValueError: for a seed that is none of those, or a list of another length.
    """
    if is_integer(seed):
        return [check_seed("seed", seed) + i for i in range(num_envs)]
    if seed is None:
        return [None] * num_envs
    if isinstance(seed, (list, tuple, np.ndarray)):
        seeds = [check_seed("seed", s) for s in list(seed)]
        if len(seeds) != num_envs:
            raise ValueError(f"got {len(seeds)} seeds for {num_envs} envs")
        return seeds
    raise TypeError(
        f"seed must be None, an integer >= 0 or a list of {num_envs} of them, got {shown(seed)} ({type(seed).__name__})"
    )


def step_actions(
    actions: Any, num_envs: int, continuous: bool, n_actions: int, where: Callable[[int, int], str]
) -> NDArray[Any]:
    """``step``'s actions as an array with a leading batch of ``num_envs``; discrete ones as ``int64``.

    The engine checks the rest (``ContextualBatch.check_actions``). Continuous actions must be real
    numbers (strings, complex numbers and bools are never converted); ``uint64`` values of 2**63 and
    more are refused here, since ``int64`` would wrap them into range.

    :param where: the engine's ``_where(b, i)``, the start of a message about env ``b``'s agent ``i``.
    :raises ValueError: naming the shape, dtype or action.
    """
    actions = np.asarray(actions)
    if actions.shape[:1] != (num_envs,):
        raise ValueError(f"actions have shape {actions.shape}, expected a leading batch of {num_envs}")
    if continuous:
        if actions.dtype.kind not in "iuf":
            raise ValueError(f"continuous actions must be real numbers, got dtype {actions.dtype}")
    elif actions.dtype.kind in "ui":
        big = actions.dtype == np.uint64 and actions.ndim == 2
        if big and (actions >= n_actions).any():
            b, i = np.argwhere(actions >= n_actions)[0]
            raise ValueError(where(b, i) + f"action {int(actions[b, i])} is outside Discrete({n_actions})")
        actions = actions.astype(np.int64, copy=False)
    return actions


class BatchedJointVectorEnv(VectorEnv):
    """B episodes of one task stepped as arrays, as a Gymnasium ``VectorEnv`` of joint views.

    :param task_class: the batched task.
    :param num_envs: B.
    :param render_mode: ``None`` or ``"rgb_array"`` (``render()`` returns B frames).
    :param kwargs: the env arguments of :class:`~cmarl_envs.core.base.CMARLParallelEnv`
        (contexts, permutation, ``max_cycles``, ``masked_actions``) and the task's own.

    ``info`` of a step: ``individual_reward`` ``[B, n]``; where episodes ended,
    ``cmarl_episode`` (one ``[B]`` array per statistic) with its ``_cmarl_episode`` flags and
    their ``context``; ``context_id`` ``[B]``; ``masked_action_replaced`` ``[B, n]`` under
    ``masked_actions="noop"``.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"]}

    def __init__(
        self, task_class: type[BatchedTask], num_envs: int, render_mode: str | None = None, **kwargs: Any
    ) -> None:
        engine_keys = (
            "context_distribution",
            "contexts",
            "context_selector",
            "hide_context",
            "obs_context_features",
            "permute_agents",
            "max_cycles",
            "masked_actions",
        )
        num_envs = check_int("num_envs", num_envs, low=1)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(
                f"render_mode={shown(render_mode)}: expected None or 'rgb_array' (a vector env returns its "
                "envs' frames and opens no window; render_mode='human' is for one env)"
            )
        engine_kwargs = {k: kwargs.pop(k) for k in engine_keys if k in kwargs}
        kwargs.pop("action_mask_in_obs", None)  # the joint view always carries masks
        self.render_context = bool(kwargs.pop("render_context", False))
        task = task_class(num_envs=num_envs, **kwargs)
        self.engine = ContextualBatch(task, **engine_kwargs)
        self.task, self.num_envs, self.render_mode = task, num_envs, render_mode
        n_actions = None if task.continuous_shape is not None else task.n_actions
        self.single_observation_space = joint_observation_space(
            task.n_agents, self.engine.obs_dim, task.state_dim, n_actions
        )
        self.single_action_space = joint_action_space(task.n_agents, task.n_actions, task.continuous_shape)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.metadata = {**self.metadata, "render_fps": task.render_fps, "name": task.name}
        self._autoreset = np.zeros(num_envs, bool)
        self._ever_reset = np.zeros(num_envs, bool)
        self._started = False

    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """Reset every env (or those in ``options["reset_mask"]``); env ``i`` gets ``seed + i``.

        ``seed`` is None, an integer >= 0 (numpy integers too) or a sequence of ``num_envs``
        of them (None allowed); ``options["reset_mask"]`` a ``[num_envs]`` bool array.
        """
        check_usable(self.closed)
        mask, seeds, pinned = reset_arguments(seed, options, self.num_envs, self._ever_reset)
        ids = np.flatnonzero(mask)
        self.engine.reset(ids, seeds=[seeds[i] for i in ids], pinned=[pinned] * len(ids))
        self._autoreset[ids] = False
        self._ever_reset[ids] = True
        self._started = True
        return self._observation(), self._reset_info(ids)

    def step(
        self, actions: NDArray[Any]
    ) -> tuple[dict[str, NDArray[Any]], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """Step every env; envs that ended at the previous step are reset instead."""
        check_usable(self.closed, self._started)
        eng = self.engine
        continuous = self.task.continuous_shape is not None
        actions = step_actions(actions, self.num_envs, continuous, eng.n_actions, eng._where)
        if self._autoreset.any():
            actions = actions.copy()
            actions[self._autoreset] = 0  # ignored: these envs are reset below
        eng.step(actions)
        reward, terminated, truncated = eng.reward.copy(), eng.terminated.copy(), eng.truncated.copy()
        info: dict[str, Any] = {"individual_reward": eng.individual_rewards()}
        if eng.masked_actions == "noop":
            info["masked_action_replaced"] = eng.replaced.copy()  # [B, n]
        ended = np.flatnonzero(terminated | truncated)
        if ended.size:
            info[EPISODE_KEY] = self._stack([eng.episode_info(b) for b in ended], ended)
            info["_" + EPISODE_KEY] = self._flags(ended)
            info["context"] = self._objects([eng.contexts[b] for b in ended], ended)
            info["_context"] = info["_" + EPISODE_KEY]
        restart = np.flatnonzero(self._autoreset)
        if restart.size:
            eng.reset(restart)
            reward[restart] = 0.0
        info["context_id"] = np.array(eng.context_ids, dtype=object)
        self._autoreset = terminated | truncated
        return self._observation(), reward, terminated, truncated, info

    def _observation(self) -> dict[str, NDArray[Any]]:
        eng = self.engine
        obs = {"obs": eng.observations(), "state": eng.state()}
        if self.task.continuous_shape is None:
            obs["action_mask"] = eng.action_masks()
        return obs

    def _reset_info(self, ids: NDArray[np.int64]) -> dict[str, Any]:
        eng = self.engine
        present = self._flags(ids)
        return {
            "context": self._objects([eng.contexts[b] for b in ids], ids),
            "_context": present,
            "context_id": np.array(eng.context_ids, dtype=object),
        }

    def _flags(self, ids: NDArray[np.int64]) -> NDArray[np.bool_]:
        """``[B]`` True at ``ids`` (``np.isin(np.arange(B), ids)``, cheaper)."""
        out = np.zeros(self.num_envs, bool)
        out[ids] = True
        return out

    def _objects(self, values: list[Any], ids: NDArray[np.int64]) -> NDArray[Any]:
        out = np.full(self.num_envs, None, dtype=object)
        for b, v in zip(ids, values):
            out[b] = copy_tree(v)  # callers keep infos; they must not alias the live context
        return out

    def _stack(self, stats: list[Mapping[str, Any]], ids: NDArray[np.int64]) -> dict[str, NDArray[Any]]:
        out: dict[str, NDArray[Any]] = {}
        for key in stats[0]:
            col = np.zeros(self.num_envs, dtype=np.asarray(stats[0][key]).dtype)
            col[ids] = [s[key] for s in stats]
            out[key] = col
        return out

    def render(self) -> tuple[NDArray[np.uint8], ...] | None:
        """One frame per env when ``render_mode="rgb_array"`` (captioned when ``render_context=True``)."""
        if self.render_mode is None:
            return None
        frames = [self.task.render(b, self.engine.entity_labels(b)) for b in range(self.num_envs)]
        if self.render_context:
            from cmarl_envs.core.render import add_caption, context_lines

            contexts = self.engine.contexts
            frames = [add_caption(f, context_lines(contexts[b], f.shape[1]), size=12) for b, f in enumerate(frames)]
        return tuple(frames)

    def close_extras(self, **kwargs: Any) -> None:
        """Release the simulator."""
        self.task.close()
