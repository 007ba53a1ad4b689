"""Our tasks as BenchMARL's ``cmarl`` task family, built as its ``vmas`` family is.

``CmarlTask.BALANCE.get_from_yaml()`` reads ``conf/task/cmarl/balance.yaml`` beside this file
(every key an argument of :func:`cmarl_envs.make`); the env is
:func:`cmarl_envs.torchrl.make_torchrl_env`, batched natively like ``VmasEnv``.
"""

from __future__ import annotations

import copy
import pathlib
from collections.abc import Callable
from typing import Any

import torch
import yaml
from benchmarl.environments.common import Task, TaskClass
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import EnvBase

from cmarl_envs.core.registry import family, task_module
from cmarl_envs.torchrl import EPISODE, GROUP, make_torchrl_env

#: the folder BenchMARL's hydra path searches for ``task/cmarl/<task>.yaml``.
CONF_DIR = pathlib.Path(__file__).parent / "conf"
ENV_NAME = "cmarl"


def task_yaml(name: str) -> pathlib.Path:
    """The YAML config of task ``name`` (``conf/task/cmarl/<name>.yaml``)."""
    return CONF_DIR / "task" / ENV_NAME / f"{name}.yaml"


def _group(spec: Composite, key: str) -> Composite:
    """``{"agents": {key: ...}}`` out of an unbatched full spec."""
    return Composite({GROUP: Composite({key: spec[GROUP, key]}, shape=spec[GROUP].shape)})


class CmarlClass(TaskClass):
    """One cmarl task for BenchMARL: its env, specs, limits and logged statistics."""

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any
    ) -> Callable[[], EnvBase]:
        """A maker of ``num_envs`` native batched episodes (traffic's sharded over one SUMO worker per env).

        Env ``i`` of experiment seed ``s`` gets seed ``s * num_envs + i``: our vector envs seed env ``i``
        with ``seed + i`` (Gymnasium's rule), so passing ``s`` itself would give seeds ``s`` and ``s + 1``
        all but one of the same episode streams (VMAS seeds a whole batch from ``s``).
        """
        config = copy.deepcopy(self.config)
        name = self.name.lower()
        if family(name) == "physics":
            config["continuous_actions"] = continuous_actions
        base = None if seed is None else seed * num_envs
        return lambda: make_torchrl_env(name, num_envs, device=device, seed=base, **config)

    def supports_continuous_actions(self) -> bool:
        """Physics tasks take ``continuous_actions=True``."""
        return family(self.name.lower()) == "physics"

    def supports_discrete_actions(self) -> bool:
        """Every task has discrete actions."""
        return True

    def has_render(self, env: EnvBase) -> bool:
        """The native env draws no frames (``cmarl_envs.make(..., render_mode="rgb_array")`` does)."""
        return False

    def max_steps(self, env: EnvBase) -> int:
        """The episode limit: the config's ``max_cycles``, else the task's default."""
        given = self.config.get("max_cycles")
        return int(given) if given is not None else int(task_module(self.name.lower()).task_class.default_max_cycles)

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        """One group of every agent, ``{"agents": ["agent_0", ...]}``."""
        n = env.full_action_spec_unbatched[GROUP, "action"].shape[0]
        return {GROUP: [f"agent_{i}" for i in range(n)]}

    def observation_spec(self, env: EnvBase) -> Composite:
        """``("agents", "observation")``."""
        return _group(env.full_observation_spec_unbatched, "observation")

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        """``("agents", "action_mask")`` where the task forbids actions (skirmish, traffic); physics has none."""
        spec = env.full_observation_spec_unbatched
        if family(self.name.lower()) == "physics" or "action_mask" not in spec[GROUP].keys():
            return None
        return _group(spec, "action_mask")

    def info_spec(self, env: EnvBase) -> Composite | None:
        """``("agents", "info")``: each agent's ``individual_reward``."""
        return _group(env.full_observation_spec_unbatched, "info")

    def state_spec(self, env: EnvBase) -> Composite | None:
        """``"state"``, the global state that MAPPO's critic and QMIX's mixer read."""
        return Composite({"state": env.full_observation_spec_unbatched["state"]})

    def action_spec(self, env: EnvBase) -> Composite:
        """``("agents", "action")``."""
        return env.full_action_spec_unbatched

    @staticmethod
    def env_name() -> str:
        """The family's name in ``task=cmarl/<task>``."""
        return ENV_NAME

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """Each episode statistic (return, length, success, battle_won, ...) averaged over the episodes that ended."""
        done = batch.get(("next", "done")).squeeze(-1)
        if not bool(done.any()):
            return {}
        stats = batch.get(("next", EPISODE))
        return {f"collection/{EPISODE}/{k}": v[done].to(torch.float).mean().item() for k, v in stats.items(True, True)}


class CmarlTask(Task):
    """Enum of our tasks for BenchMARL; ``CmarlTask.PROTOSS_5_VS_5.get_from_yaml()`` gives a task."""

    BALANCE = None
    DISPERSION = None
    PASSAGE = None
    REVERSE_TRANSPORT = None
    WHEEL = None
    TERRAN_5_VS_5 = None
    TERRAN_5_VS_6 = None
    TERRAN_10_VS_10 = None
    TERRAN_10_VS_11 = None
    PROTOSS_5_VS_5 = None
    PROTOSS_5_VS_6 = None
    PROTOSS_10_VS_10 = None
    PROTOSS_10_VS_11 = None
    ZERG_5_VS_5 = None
    ZERG_5_VS_6 = None
    ZERG_10_VS_10 = None
    ZERG_10_VS_11 = None
    TRAFFIC_GRID3X4 = None
    TRAFFIC_GRID4X4 = None
    TRAFFIC_NET = None
    TRAFFIC_JINAN_3X4 = None
    TRAFFIC_HANGZHOU_4X4 = None
    TRAFFIC_NEWYORK_16X1 = None
    TRAFFIC_CITYFLOW = None

    @staticmethod
    def associated_class() -> type[CmarlClass]:
        """The class that builds our tasks."""
        return CmarlClass

    def get_from_yaml(self, path: str | None = None) -> CmarlClass:
        """The task with its config read from ``path``, by default our ``conf/task/cmarl/<task>.yaml``."""
        source = pathlib.Path(path) if path is not None else task_yaml(self.name.lower())
        config = yaml.safe_load(source.read_text()) or {}
        config.pop("defaults", None)  # hydra's list, not an env argument
        return self.get_task(config=config)


def register() -> None:
    """Add the ``cmarl`` family to BenchMARL's registries, so ``task=cmarl/<task>`` resolves in its hydra path."""
    from benchmarl import environments

    if CmarlTask not in environments.tasks:
        environments.tasks.append(CmarlTask)
    for task in CmarlTask:
        environments.task_config_registry[f"{ENV_NAME}/{task.name.lower()}"] = task
