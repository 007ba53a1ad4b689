"""The TorchRL specs of a cmarl task in the multi-agent layout of ``VmasEnv`` and BenchMARL.

One agent group, :data:`GROUP`, stacks the agents along the dimension after the batch:

- ``("agents", "observation")`` ``[B, n, obs_dim]`` float32, ``("agents", "action_mask")``
  ``[B, n, A]`` bool (discrete tasks), ``("agents", "info", "individual_reward")`` ``[B, n, 1]``;
- ``("agents", "action")`` ``[B, n]`` int64 (or ``[B, n, d]`` in ``[-1, 1]``);
- ``("agents", "reward")`` ``[B, n, 1]``: the team reward, the same for every agent;
- ``done``, ``terminated``, ``truncated`` ``[B, 1]`` at the root and ``[B, n, 1]`` in the group;
- ``"state"`` ``[B, state_dim]``; ``("episode", <stat>)`` ``[B, 1]``, each statistic of an
  episode at the step it ends (0 elsewhere); ``("context", <feature>)`` ``[B, k]`` (float32,
  int64 for integer features) and
  ``("context", "agent_to_entity")`` ``[B, n]``, the running episode's context in entity order.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from cmarl_envs.core.context import ContextFeature

#: the agent group's key (the name ``VmasEnv`` and BenchMARL's VMAS tasks give one group of all agents).
GROUP = "agents"
#: the episode statistics' key at the root of the tensordict.
EPISODE = "episode"
#: the running episode's context at the root of the tensordict.
CONTEXT = "context"
DONE_KEYS = ("done", "terminated", "truncated")


@dataclass(frozen=True)
class Layout:
    """The sizes a task's specs are built from (one env; the batch is added by :func:`make_specs`)."""

    n_agents: int
    obs_dim: int
    state_dim: int
    n_actions: int
    continuous_shape: tuple[int, ...] | None
    #: ``{stat: numpy dtype}`` of the episode statistics, in the order the engine gives them.
    episode_stats: Mapping[str, np.dtype]
    #: ``{feature: (k, integer)}``: a feature's number of values (1 for a scalar), and whether they are integers.
    context_sizes: Mapping[str, tuple[int, bool]]


def context_sizes(features: tuple[ContextFeature, ...]) -> dict[str, tuple[int, bool]]:
    """``{feature: (k, integer)}`` for the numeric context entries (``k`` = 1 for a scalar feature)."""
    return {f.name: (1 if f.size is None else int(f.size), bool(f.integer)) for f in features}


def torch_dtype(dtype: np.dtype) -> torch.dtype:
    """The tensordict dtype of a statistic: bools stay bool, integers int64, reals float32."""
    if dtype.kind == "b":
        return torch.bool
    if dtype.kind in "iu":
        return torch.int64
    return torch.float32


def _flag(shape: tuple[int, ...], device: Any) -> Categorical:
    return Categorical(n=2, shape=torch.Size(shape), dtype=torch.bool, device=device)


def make_specs(layout: Layout, num_envs: int, device: Any) -> dict[str, Composite]:
    """``{"observation", "action", "reward", "done"}``: the four full specs of a ``[num_envs]`` batch."""
    B, n = num_envs, layout.n_agents
    agents: dict[str, Any] = {
        "observation": Unbounded(shape=(B, n, layout.obs_dim), dtype=torch.float32, device=device),
        "info": Composite(
            {"individual_reward": Unbounded(shape=(B, n, 1), dtype=torch.float32, device=device)},
            shape=(B, n),
            device=device,
        ),
    }
    if layout.continuous_shape is None:
        agents["action_mask"] = _flag((B, n, layout.n_actions), device)
        action: Any = Categorical(n=layout.n_actions, shape=(B, n), dtype=torch.int64, device=device)
    else:
        shape = (B, n, *layout.continuous_shape)
        action = Bounded(low=-1.0, high=1.0, shape=shape, dtype=torch.float32, device=device)
    episode = Composite(
        {k: Unbounded(shape=(B, 1), dtype=torch_dtype(d), device=device) for k, d in layout.episode_stats.items()},
        shape=(B,),
        device=device,
    )
    context = Composite(
        {
            **{
                k: Unbounded(shape=(B, s), dtype=torch.int64 if integer else torch.float32, device=device)
                for k, (s, integer) in layout.context_sizes.items()
            },
            "agent_to_entity": Unbounded(shape=(B, n), dtype=torch.int64, device=device),
        },
        shape=(B,),
        device=device,
    )
    observation = Composite(
        {
            GROUP: Composite(agents, shape=(B, n), device=device),
            "state": Unbounded(shape=(B, layout.state_dim), dtype=torch.float32, device=device),
            EPISODE: episode,
            CONTEXT: context,
        },
        shape=(B,),
        device=device,
    )
    group_action = Composite({"action": action}, shape=(B, n), device=device)
    group_reward = Composite({"reward": Unbounded(shape=(B, n, 1), dtype=torch.float32, device=device)}, shape=(B, n))
    group_done = Composite({k: _flag((B, n, 1), device) for k in DONE_KEYS}, shape=(B, n), device=device)
    done = Composite({**{k: _flag((B, 1), device) for k in DONE_KEYS}, GROUP: group_done}, shape=(B,), device=device)
    return {
        "observation": observation,
        "action": Composite({GROUP: group_action}, shape=(B,), device=device),
        "reward": Composite({GROUP: group_reward}, shape=(B,), device=device),
        "done": done,
    }
