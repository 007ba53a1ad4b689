"""Names and discovery: ``make``, ``list_envs``, and the Gymnasium ids.

The table maps each snake_case task name to the module that holds it. Modules are
imported on first use, so importing ``cmarl_envs`` never loads a family's simulator.
"""

from __future__ import annotations

import importlib
from types import MappingProxyType, ModuleType
from typing import Any

import gymnasium
from pettingzoo import ParallelEnv

#: task name -> versioned module (``parallel_env``, ``env``, ``raw_env``, ``task_class``).
TASKS: MappingProxyType[str, str] = MappingProxyType(
    {
        "balance": "cmarl_envs.physics.balance_v0",
        "dispersion": "cmarl_envs.physics.dispersion_v0",
        "passage": "cmarl_envs.physics.passage_v0",
        "reverse_transport": "cmarl_envs.physics.reverse_transport_v0",
        "wheel": "cmarl_envs.physics.wheel_v0",
        **{
            f"{race}_{size}": "cmarl_envs.skirmish.skirmish_v0"
            for race in ("terran", "protoss", "zerg")
            for size in ("5_vs_5", "5_vs_6", "10_vs_10", "10_vs_11")
        },
        "traffic_grid3x4": "cmarl_envs.traffic.grid_v0",
        "traffic_grid4x4": "cmarl_envs.traffic.grid_v0",
        "traffic_net": "cmarl_envs.traffic.net_v0",
        "traffic_jinan_3x4": "cmarl_envs.traffic.city_v0",
        "traffic_hangzhou_4x4": "cmarl_envs.traffic.city_v0",
        "traffic_newyork_16x1": "cmarl_envs.traffic.city_v0",
        "traffic_cityflow": "cmarl_envs.traffic.city_v0",
    }
)

#: constructor arguments a name stands for, where one module holds several presets.
PRESETS: MappingProxyType[str, dict[str, Any]] = MappingProxyType(
    {
        **{name: {"scenario": name} for name, module in TASKS.items() if module.startswith("cmarl_envs.skirmish.")},
        "traffic_grid3x4": {"rows": 3, "cols": 4},
        "traffic_grid4x4": {"rows": 4, "cols": 4},
        "traffic_jinan_3x4": {"city": "jinan_3x4"},
        "traffic_hangzhou_4x4": {"city": "hangzhou_4x4"},
        "traffic_newyork_16x1": {"city": "newyork_16x1"},
    }
)

#: families whose batched task steps B > 1 episodes in one process (libsumo cannot).
NATIVE_VECTOR_FAMILIES = frozenset({"physics", "skirmish"})


def family(name: str) -> str:
    """The family of task ``name`` (``"physics"``, ``"skirmish"``, ``"traffic"``)."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; available: {list_envs()}")
    return TASKS[name].split(".")[1]


NAMESPACE = "cmarl_envs"


def list_envs(family: str | None = None) -> list[str]:
    """Every task name that :func:`make` accepts, or those of one family (``"physics"``)."""
    if family is None:
        return list(TASKS)
    names = [name for name, module in TASKS.items() if module.split(".")[1] == family]
    if not names:
        families = sorted({module.split(".")[1] for module in TASKS.values()})
        raise ValueError(f"unknown family {family!r}; families: {families}")
    return names


def is_available(name: str) -> bool:
    """Whether task ``name`` can be built here (its family's simulator imports)."""
    try:
        task_module(name)
    except ImportError:
        return False
    return True


def task_module(name: str) -> ModuleType:
    """The versioned module of task ``name``."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; available: {list_envs()}")
    return importlib.import_module(TASKS[name])


def make(name: str, **kwargs: Any) -> ParallelEnv:
    """Build task ``name`` as a PettingZoo ParallelEnv; ``kwargs`` go to its constructor."""
    return task_module(name).parallel_env(**{**PRESETS.get(name, {}), **kwargs})


def gym_id(name: str, version: int = 0) -> str:
    """The Gymnasium id of task ``name``, e.g. ``cmarl_envs/ReverseTransport-v0``."""
    camel = "".join(part.capitalize() for part in name.split("_"))
    return f"{NAMESPACE}/{camel}-v{version}"


def make_joint(name: str, **kwargs: Any) -> gymnasium.Env:
    """Gymnasium entry point: the joint-agent view of task ``name``."""
    from cmarl_envs.wrappers.joint import JointAgentEnv

    if "num_workers" in kwargs:  # reaches here from make_vec's sync/async modes, or traffic's (no native env)
        raise TypeError(
            f"num_workers={kwargs['num_workers']!r} is an argument of the native vector env only "
            f"(make_vec with the default vectorization mode, families {sorted(NATIVE_VECTOR_FAMILIES)}); "
            "for other families use make_vec(..., vectorization_mode='async')"
        )
    return JointAgentEnv(make(name, **kwargs))


def make_vector(
    name: str, num_envs: int = 1, num_workers: int | None = None, **kwargs: Any
) -> gymnasium.vector.VectorEnv:
    """Gymnasium vector entry point: ``num_envs`` episodes of task ``name`` in one process, or, with
    ``num_workers`` >= 2, sharded over that many processes (:mod:`cmarl_envs.core.sharded_vector`)."""
    from cmarl_envs.core.checks import is_integer
    from cmarl_envs.core.vector import BatchedJointVectorEnv

    kwargs = {**PRESETS.get(name, {}), **kwargs}
    if not (num_workers is None or (is_integer(num_workers) and num_workers == 1)):
        from cmarl_envs.core.sharded_vector import ShardedVectorEnv  # it checks num_workers

        return ShardedVectorEnv(task_module(name).task_class, num_envs=num_envs, num_workers=num_workers, **kwargs)
    return BatchedJointVectorEnv(task_module(name).task_class, num_envs=num_envs, **kwargs)


def register_gymnasium_ids() -> None:
    """Register every task's joint view (and native vector env) with Gymnasium."""
    for name in TASKS:
        env_id = gym_id(name)
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point=make_joint,
            vector_entry_point=make_vector if family(name) in NATIVE_VECTOR_FAMILIES else None,
            kwargs={"name": name},
            disable_env_checker=False,
        )
