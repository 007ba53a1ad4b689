"""A native batched TorchRL env: B episodes of one cmarl task, stepped by one call of our batched step.

:class:`NativeTorchRLEnv` drives our Gymnasium vector env (the engine behind ``gymnasium.make_vec``):
:class:`~cmarl_envs.core.vector.BatchedJointVectorEnv` in this process, or
:class:`~cmarl_envs.core.sharded_vector.ShardedVectorEnv` over worker processes (traffic, one
SUMO per process, always), and speaks TorchRL's multi-agent layout (:mod:`cmarl_envs.torchrl.specs`).
The simulation runs on the CPU; every tensor is on ``device``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from gymnasium.vector import VectorEnv
from numpy.typing import NDArray
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase

from cmarl_envs.core.checks import check_int, check_seed, is_integer, shown
from cmarl_envs.core.engine import EPISODE_KEY
from cmarl_envs.core.registry import NATIVE_VECTOR_FAMILIES, PRESETS, family, task_module
from cmarl_envs.core.vector import BatchedJointVectorEnv
from cmarl_envs.torchrl.specs import CONTEXT, DONE_KEYS, EPISODE, GROUP, Layout, context_sizes, make_specs, torch_dtype

_NUMPY = {torch.float32: np.float32, torch.int64: np.int64, torch.bool: np.bool_}


_NEW_UNSAFE = getattr(TensorDict, "_new_unsafe", None)  # private in tensordict (0.x): looked up once, optional


def _tensordict(source: dict[str, Any], batch_size: torch.Size, device: torch.device) -> TensorDict:
    """``TensorDict(source, batch_size=batch_size, device=device)`` without its checks and conversions.

    For sources whose every value is already a tensor (or a tensordict) on ``device`` whose shape starts
    with ``batch_size``, as :meth:`NativeTorchRLEnv._output` builds them. ``TensorDict._new_unsafe`` is
    tensordict's own constructor of that case (TorchRL's ``GymLikeEnv`` builds its steps' outputs with it);
    the checked constructor costs several times more per tensordict, five a step.
    """
    if _NEW_UNSAFE is None:  # a tensordict without it: the checked constructor, the same result
        return TensorDict(source, batch_size=batch_size, device=device)
    return _NEW_UNSAFE(source, batch_size=batch_size, device=device)


def probe_layout(vec: BatchedJointVectorEnv) -> Layout:
    """The sizes of ``vec``'s task, and its episode statistics' names and dtypes from one (unseeded) reset."""
    vec.reset()
    eng, task = vec.engine, vec.task
    return Layout(
        n_agents=task.n_agents,
        obs_dim=eng.obs_dim,
        state_dim=task.state_dim,
        n_actions=task.n_actions,
        continuous_shape=task.continuous_shape,
        episode_stats={k: np.asarray(v).dtype for k, v in eng.episode_info(0).items()},
        context_sizes=context_sizes(task.features),
    )


def vector_backend(
    name: str, num_envs: int, num_workers: int | None, kwargs: dict[str, Any]
) -> tuple[VectorEnv, Layout]:
    """Our vector env of ``num_envs`` episodes of task ``name`` (sharded over ``num_workers``), and its layout."""
    task_class = task_module(name).task_class
    kwargs = {**PRESETS.get(name, {}), **kwargs}
    if family(name) not in NATIVE_VECTOR_FAMILIES and num_envs > 1:
        if num_workers not in (None, num_envs):
            raise ValueError(
                f"num_workers={shown(num_workers)}: {name} runs one simulation per process, so num_workers "
                f"must be num_envs={num_envs} (or None)"
            )
        num_workers = num_envs
    if num_workers is None or (is_integer(num_workers) and num_workers == 1):
        vec = BatchedJointVectorEnv(task_class, num_envs=num_envs, **kwargs)
        return vec, probe_layout(vec)
    from cmarl_envs.core.sharded_vector import ShardedVectorEnv  # it checks num_workers

    probe = BatchedJointVectorEnv(task_class, num_envs=1, **kwargs)  # closed before the workers start (libsumo)
    try:
        layout = probe_layout(probe)
    finally:
        probe.close()
    return ShardedVectorEnv(task_class, num_envs=num_envs, num_workers=num_workers, **kwargs), layout


class NativeTorchRLEnv(EnvBase):
    """Task ``name`` as a TorchRL env of ``batch_size=[num_envs]`` (``[]`` when ``num_envs`` is None).

    :param name: a task of :func:`cmarl_envs.list_envs`.
    :param num_envs: B, the episodes stepped together; ``None`` gives one unbatched episode,
        the form ``SerialEnv`` and ``ParallelEnv`` stack.
    :param num_workers: physics and skirmish: ``None`` or 1 steps all B in this process, W >= 2
        shards them over W processes (``make_vec(..., num_workers=W)``). Traffic always runs one
        SUMO per worker process (W = B).
    :param device: where the tensors live (the simulation stays on the CPU).
    :param seed: seeds the first reset: env ``i`` gets ``seed + i``, as ``make_vec(...).reset(seed=seed)``.
    :param kwargs: the env's and the task's arguments, as :func:`cmarl_envs.make` takes them.

    Masked actions: the action spec carries each step's masks, so ``env.rand_action()`` and
    ``env.rollout()`` without a policy sample legal actions only; with ``masked_actions="raise"``
    (the default) an illegal action is a ``ValueError`` naming the env and agent.
    """

    def __init__(
        self,
        name: str,
        num_envs: int | None = None,
        *,
        num_workers: int | None = None,
        device: Any = "cpu",
        seed: int | None = None,
        **kwargs: Any,
    ) -> None:
        task_module(name)  # unknown names: the registry's message
        batched = num_envs is not None
        B = check_int("num_envs", num_envs, low=1) if batched else 1
        if "render_mode" in kwargs:
            raise TypeError("render_mode: the native TorchRL env does not render; use cmarl_envs.make for frames")
        if seed is not None and not is_integer(seed):
            raise TypeError(f"seed must be None or an integer >= 0, got {shown(seed)}")
        self.name, self.num_envs, self.batched = name, B, batched
        self._vec, self.layout = vector_backend(name, B, num_workers, kwargs)
        super().__init__(device=device, batch_size=torch.Size([B] if batched else []))
        specs = make_specs(self.layout, B, self.device)
        if not batched:  # built for one env, then the batch dimension dropped
            specs = {k: v.squeeze(0) for k, v in specs.items()}
        self.full_observation_spec = specs["observation"]
        self.full_action_spec = specs["action"]
        self.full_reward_spec = specs["reward"]
        self.full_done_spec = specs["done"]
        sizes = self.layout.context_sizes
        self._context = {k: np.zeros((B, s), np.int64 if i else np.float32) for k, (s, i) in sizes.items()}
        self._agent_to_entity = np.zeros((B, self.layout.n_agents), np.int64)
        # [3, B]: the latest done, terminated and truncated flags (DONE_KEYS' order), written in place (the
        # env is a torch Module: its attribute assignment is not free)
        self._flags = np.zeros((len(DONE_KEYS), B), bool)
        self._episode_dtypes = {k: torch_dtype(d) for k, d in self.layout.episode_stats.items()}
        self._sizes = torch.Size([B]), torch.Size([B, self.layout.n_agents])
        # the action spec's mask as last set (the tensor and, on the CPU, the array it shares memory with)
        self._spec_mask: torch.Tensor | None = None
        self._spec_mask_array: NDArray[np.bool_] | None = None
        self._seed: int | None = None
        if seed is not None:
            self.set_seed(seed)

    # ------------------------------------------------------------------ access
    @property
    def vector_env(self) -> VectorEnv:
        """Our Gymnasium vector env underneath (in process: its ``engine`` holds ``contexts`` and ``context_ids``)."""
        return self._vec

    @property
    def group_map(self) -> dict[str, list[str]]:
        """``{"agents": [agent_0, ...]}``, as ``VmasEnv.group_map``."""
        return {GROUP: [f"agent_{i}" for i in range(self.layout.n_agents)]}

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        # Applied at the next reset, as make_vec's reset(seed=...): a partial reset reseeds only its envs.
        self._seed = None if seed is None else check_seed("seed", seed)

    # -------------------------------------------------------------------- reset
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = self._reset_mask(tensordict)
        ids = np.flatnonzero(mask)
        seed, self._seed = self._seed, None
        options = None if mask.all() else {"reset_mask": mask}
        obs, info = self._vec.reset(seed=seed, options=options)
        self._read_contexts(ids, info["context"])
        self._flags[:, ids] = False
        reward = None  # a reset has none
        return self._output(obs, reward, np.zeros((self.num_envs, self.layout.n_agents)), self._episode(None))

    def _reset_mask(self, tensordict: TensorDictBase | None) -> NDArray[np.bool_]:
        """``[B]``: the envs TorchRL asks to reset (root ``_reset`` or any agent's), all without one."""
        if tensordict is None:
            return np.ones(self.num_envs, bool)
        flags = []
        for key in ("_reset", (GROUP, "_reset")):
            value = tensordict.get(key, None)
            if value is not None:
                flags.append(value.reshape(self.num_envs, -1).any(-1).cpu().numpy())
        if not flags:
            return np.ones(self.num_envs, bool)
        return np.logical_or.reduce(flags)

    def _read_contexts(self, ids: NDArray[np.int64], contexts: Sequence[Mapping[str, Any] | None]) -> None:
        # A Python loop over the envs that reset only: their contexts are dicts of the engine's draw.
        for b in ids:
            context = contexts[b]
            for k, column in self._context.items():
                column[b] = np.asarray(context[k]).reshape(-1)
            self._agent_to_entity[b] = context["agent_to_entity"]

    # --------------------------------------------------------------------- step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get((GROUP, "action"))
        if not self.batched:
            action = action.unsqueeze(0)
        actions = action.detach().cpu().numpy()
        obs, reward, terminated, truncated, info = self._vec.step(actions)
        flags = self._flags
        flags[1], flags[2] = terminated, truncated
        np.logical_or(flags[1], flags[2], out=flags[0])
        return self._output(obs, reward, info["individual_reward"], self._episode(info))

    def _episode(self, info: Mapping[str, Any] | None) -> dict[str, torch.Tensor]:
        """``{stat: [B, 1]}``: each statistic of the episodes that ended this step, 0 elsewhere."""
        B = self.num_envs
        dtypes = self._episode_dtypes
        stats = None if info is None else info.get(EPISODE_KEY)
        if stats is None:  # no episode ended: zeros
            return {k: torch.zeros((B, 1), dtype=d) for k, d in dtypes.items()}
        for k in stats:
            if k not in dtypes:
                raise RuntimeError(f"{self.name}: episode statistic {k!r} is not in the spec {list(dtypes)}")
        ended = info["_" + EPISODE_KEY]
        out = {}
        for k, d in dtypes.items():
            column = stats.get(k)
            if column is None:
                out[k] = torch.zeros((B, 1), dtype=d)
            else:  # np.where makes a fresh array, 0 where no episode ended
                out[k] = torch.from_numpy(np.where(ended, column, 0).astype(_NUMPY[d], copy=False).reshape(B, 1))
        return out

    # ------------------------------------------------------------------- output
    def _output(
        self,
        obs: Mapping[str, NDArray[Any]],
        reward: NDArray[np.float64] | None,
        individual: NDArray[np.float64],
        episode: Mapping[str, torch.Tensor],
    ) -> TensorDictBase:
        # Every tensor has memory of its own, written this step (a stored trajectory must not alias arrays the
        # engine may reuse, nor another step's tensors): numpy makes each array (a copy, or a fresh result) and
        # torch.from_numpy wraps it, a fraction of the fixed cost of torch.tensor and of torch's own ops, which
        # counts at small B. Each tensordict is built with its batch size, from tensors of that leading shape,
        # by _tensordict, without TensorDict's checks.
        B, n, dev = self.num_envs, self.layout.n_agents, self.device
        cpu = dev.type == "cpu"
        B1, Bn = self._sizes

        def t(x: NDArray[Any]) -> torch.Tensor:  # x: a fresh array of the right dtype
            out = torch.from_numpy(x)
            return out if cpu else out.to(dev)

        # the root's flags are the rows of a copy of [3, B] _flags; the group's, the same for each of the n
        # agents, the rows of its np.repeat
        flags = self._flags.copy()
        spread = np.repeat(flags, n, axis=1)
        agents: dict[str, Any] = {
            "observation": t(np.array(obs["obs"], dtype=np.float32)),
            **{k: t(spread[i].reshape(B, n, 1)) for i, k in enumerate(DONE_KEYS)},
            "info": _tensordict({"individual_reward": t(individual.astype(np.float32).reshape(B, n, 1))}, Bn, dev),
        }
        if reward is not None:
            agents["reward"] = t(np.repeat(reward.astype(np.float32, copy=False), n).reshape(B, n, 1))
        if "action_mask" in obs:
            mask = obs["action_mask"].astype(np.bool_)
            agents["action_mask"] = t(mask)
            self._update_spec_mask(mask, cpu)
        context = {k: t(v.copy()) for k, v in self._context.items()}
        context["agent_to_entity"] = t(self._agent_to_entity.copy())
        source = {
            GROUP: _tensordict(agents, Bn, dev),
            "state": t(np.array(obs["state"], dtype=np.float32)),
            EPISODE: _tensordict({k: v if cpu else v.to(dev) for k, v in episode.items()}, B1, dev),
            CONTEXT: _tensordict(context, B1, dev),
            **{k: t(flags[i].reshape(B, 1)) for i, k in enumerate(DONE_KEYS)},
        }
        out = _tensordict(source, B1, dev)
        return out if self.batched else out.squeeze(0)

    def _update_spec_mask(self, mask: NDArray[np.bool_], cpu: bool) -> None:
        # The action spec's mask is what rand_action() and rollout() without a policy sample under: a copy of
        # the step's, set unless the spec still holds the one set last and it has these values (physics tasks'
        # masks never change; the comparison costs a fraction of update_mask's checks).
        spec = self.full_action_spec[GROUP, "action"]
        if cpu and spec.mask is self._spec_mask and np.array_equal(mask, self._spec_mask_array):
            return
        array = mask.copy()
        tensor = torch.from_numpy(array) if cpu else torch.from_numpy(array).to(self.device)
        spec.update_mask(tensor if self.batched else tensor[0])
        self._spec_mask, self._spec_mask_array = spec.mask, array

    def _step_proc_data(self, next_tensordict_out: TensorDictBase) -> TensorDictBase:
        # EnvBase.step's pass over _step's output reshapes each reward to its spec's shape and fills in the done
        # keys _step left out. _output leaves none out and gives each its spec's shape (the test
        # test_step_output_is_complete checks that the pass changes nothing), so it is skipped, unless
        # run_type_checks asks for the type checks that come with it.
        if self.run_type_checks:
            return super()._step_proc_data(next_tensordict_out)
        return next_tensordict_out

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Release the simulator."""
        self._vec.close()
        super().close(raise_if_closed=raise_if_closed)


def make_torchrl_env(
    name: str,
    num_envs: int = 1,
    *,
    num_workers: int | None = None,
    device: Any = "cpu",
    seed: int | None = None,
    **kwargs: Any,
) -> NativeTorchRLEnv:
    """Task ``name`` as a TorchRL env of ``batch_size=[num_envs]`` (:class:`NativeTorchRLEnv`, batched)."""
    return NativeTorchRLEnv(name, check_int("num_envs", num_envs, low=1), num_workers=num_workers, device=device,
                            seed=seed, **kwargs)  # fmt: skip
