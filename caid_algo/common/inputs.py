"""What ``predict`` accepts, checked against the model's sizes before anything reaches torch."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from caid_algo.common.checks import check_array, check_shape
from caid_algo.common.runner import JointDims


def observation_batch(observation: Any, dims: JointDims) -> tuple[dict[str, NDArray[Any]], bool]:
    """A joint observation (``obs [n, obs_dim]``, optional ``action_mask [n, A]``) or a batch of them, checked.

    :return: ``{"obs": [B, n, obs_dim] float32, "action_mask": [B, n, A] int8}`` and whether the
        input was a single observation (no batch axis).
    :raises TypeError: if it is not a dict with ``obs``, or holds non-numeric arrays.
    :raises ValueError: for wrong shapes, NaN or infinite observations, mask values other than 0/1,
        or an agent whose mask allows no action.
    """
    n, o, a = dims.n_agents, dims.obs_dim, dims.n_actions
    if not isinstance(observation, Mapping) or "obs" not in observation:
        raise TypeError(
            f"observation must be a dict with 'obs' [n, obs_dim] = [{n}, {o}] (or [B, {n}, {o}]) and optionally "
            f"'action_mask' [n, A] = [{n}, {a}], as the joint view returns; got {type(observation).__name__}"
        )
    obs = check_array("observation['obs']", observation["obs"], ndims=(2, 3), finite=True)
    single = obs.ndim == 2
    if single:
        check_shape("observation['obs']", obs, (n, o), "n_agents, obs_dim")
        obs = obs[None]
    else:
        check_shape("observation['obs']", obs, (max(obs.shape[0], 1), n, o), "B >= 1, n_agents, obs_dim")
    b = obs.shape[0]
    mask = observation.get("action_mask")
    if mask is None:
        allowed = np.ones((b, n, a), np.int8)
    else:
        allowed = check_array("observation['action_mask']", mask, ndims=(2 if single else 3,), finite=True)
        allowed = allowed[None] if single else allowed
        check_shape("observation['action_mask']", allowed, (b, n, a), "[B,] n_agents, n_actions")
        if ((allowed != 0) & (allowed != 1)).any():
            raise ValueError(f"observation['action_mask'] must hold 0 and 1 only, got values {np.unique(allowed)}")
        empty = np.argwhere(~allowed.any(-1))
        if len(empty):
            where = tuple(int(i) for i in empty[0][int(single) :])
            raise ValueError(
                f"observation['action_mask'] allows no action for agent {where[-1]}"
                + ("" if single else f" of batch entry {where[0]}")
                + ": every agent needs at least one allowed action"
            )
    return {"obs": obs.astype(np.float32, copy=False), "action_mask": allowed.astype(np.int8)}, single


def recurrent_state(
    state: Any, episode_start: Any, b: int, dims: JointDims, hidden_dim: int
) -> tuple[NDArray[np.float32] | None, NDArray[np.int64] | None, NDArray[np.bool_] | None]:
    """The ``state`` and ``episode_start`` of ``predict``, checked against a batch of ``b`` observations.

    :return: hidden ``[b, n, H]`` and last actions ``[b, n]`` (None without a state), and ``[b]`` starts (or None).
    """
    n, a = dims.n_agents, dims.n_actions
    hidden = last = starts = None
    if state is not None:
        if not isinstance(state, tuple | list) or len(state) != 2:
            raise TypeError(f"state must be the (hidden, last_actions) pair that predict returned, got {type(state)}")
        hidden = check_array("state[0] (hidden)", state[0], ndims=(3,), kinds="f", finite=True)
        check_shape("state[0] (hidden)", hidden, (b, n, hidden_dim), "B, n_agents, rnn_hidden_dim")
        last = check_array("state[1] (last actions)", state[1], ndims=(2,), kinds="iu")
        check_shape("state[1] (last actions)", last, (b, n), "B, n_agents")
        if ((last < -1) | (last >= a)).any():
            raise ValueError(f"state[1] (last actions) must be in [-1, {a}) (-1: none yet), got {np.unique(last)}")
    if episode_start is not None:
        starts = check_array("episode_start", episode_start, ndims=(0, 1), kinds="biu")
        if starts.shape not in ((b,), () if b == 1 else (b,)) or ((starts != 0) & (starts != 1)).any():
            raise ValueError(f"episode_start must be {b} booleans (one per batch entry), got {starts!r}")
        starts = starts.reshape(b).astype(bool)
    return hidden, last, starts
