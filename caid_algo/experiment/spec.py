"""``RunSpec``: everything that defines one run (an algorithm setting on one task, one seed, one budget).

A run is what the study, ``python -m caid_algo.train`` and a sweep trial all execute
(:func:`caid_algo.experiment.run.execute`). Its name, ``<cell>__s<seed>``, names its result
file and its checkpoint folder, so the same spec always finds its own checkpoints again.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from caid_algo.common.checks import check_choice, check_int

#: the algorithms a run can name: ``caid_algo``'s classes, and uniformly random allowed actions (no training)
ALGOS = ("CAID", "QMIX", "VDN", "QPLEX", "CWQMIX", "OWQMIX", "COLA", "VMIX", "RIIT", "ROMA", "RODE")
RANDOM = "random"


def task_name(env_id: str) -> str:
    """The cmarl task name of a Gymnasium id (``cmarl_envs/Protoss5Vs5-v0`` -> ``protoss_5_vs_5``), else the id."""
    import cmarl_envs

    for name in cmarl_envs.list_envs():
        if env_id.startswith(cmarl_envs.gym_id(name).rsplit("-v", 1)[0] + "-v"):
            return name
    return env_id.replace("/", "_").replace(":", "_")


def env_id_of(env: str) -> str:
    """A Gymnasium id from an id or a cmarl task name (``balance`` -> ``cmarl_envs/Balance-v0``)."""
    import cmarl_envs

    return cmarl_envs.gym_id(env) if env in cmarl_envs.list_envs() else env


def default_metric(env_id: str) -> str:
    """The episode statistic reported beside the return: win rate on skirmish, success on physics."""
    import cmarl_envs
    from cmarl_envs.core.registry import family

    name = task_name(env_id)
    fam = family(name) if name in cmarl_envs.list_envs() else ""
    return {"physics": "success_mean", "skirmish": "battle_won_mean"}.get(fam, "return_mean")


@dataclass(frozen=True)
class RunSpec:
    """One run.

    :param algo: ``"CAID"``, ``"QMIX"``, ``"VDN"``, ``"QPLEX"`` or ``"random"``.
    :param env_id: Gymnasium id of the task.
    :param seed: seed of the model (torch, buffer, exploration, env resets).
    :param budget: env steps to train for (0 for ``"random"``).
    :param env_kwargs: env arguments (``context_distribution`` is set by the runner: ``"train"`` to train).
    :param algo_kwargs: constructor arguments beyond the Table 2 defaults.
    :param n_envs: env copies collecting in parallel (Table 2: 8; 1 makes a resume exact).
    :param eval_every: env steps between greedy evaluations of the curve, on ``"train"`` contexts.
    :param eval_episodes: episodes per curve point.
    :param final_episodes: greedy episodes of the final evaluation, on ``"train"`` and on ``"test"`` contexts.
    :param checkpoint_every: env steps between checkpoints (model, replay buffer, progress).
    :param cell: the run's setting name (default ``<task>__<algo>``); the run is ``<cell>__s<seed>``.
    :param task: short task name (default from the id).
    :param label: the setting's name in reports (default the algorithm).
    :param metric: the episode statistic shown beside the return (default by family).
    :param group: a report group (``"pilot"``, ``"physics"``, ...).
    """

    algo: str
    env_id: str
    seed: int
    budget: int
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    algo_kwargs: dict[str, Any] = field(default_factory=dict)
    n_envs: int = 8
    eval_every: int = 20_000
    eval_episodes: int = 32
    final_episodes: int = 100
    checkpoint_every: int = 50_000
    cell: str = ""
    task: str = ""
    label: str = ""
    metric: str = ""
    group: str = "runs"

    def __post_init__(self) -> None:
        check_choice("algo", self.algo, (*ALGOS, RANDOM))
        if not isinstance(self.env_id, str) or not self.env_id:
            raise ValueError(f"env_id must be a Gymnasium id such as 'cmarl_envs/Balance-v0', got {self.env_id!r}")
        check_int("seed", self.seed, low=0, high=2**32 - 1)  # what the models take (numpy's global seeding)
        check_int("budget", self.budget, low=0)
        check_int("n_envs", self.n_envs, low=1)
        check_int("eval_every", self.eval_every, low=1)
        check_int("eval_episodes", self.eval_episodes, low=1)
        check_int("final_episodes", self.final_episodes, low=1)
        check_int("checkpoint_every", self.checkpoint_every, low=1)
        for name in ("env_kwargs", "algo_kwargs"):
            if not isinstance(getattr(self, name), dict):
                raise TypeError(f"{name} must be a dict, got {getattr(self, name)!r}")
        if "n_envs" in self.algo_kwargs:
            raise ValueError("algo_kwargs must not hold n_envs: pass RunSpec(n_envs=...), the env copies the run makes")
        task = self.task or task_name(self.env_id)
        # frozen: the defaults that depend on other fields are filled in once, here
        object.__setattr__(self, "task", task)
        object.__setattr__(self, "cell", self.cell or f"{task}__{self.algo.lower()}")
        object.__setattr__(self, "label", self.label or self.algo)
        object.__setattr__(self, "metric", self.metric or default_metric(self.env_id))
        for name in ("cell", "task", "label", "metric", "group"):
            if not isinstance(getattr(self, name), str):
                raise TypeError(f"{name} must be a str, got {getattr(self, name)!r}")
        if "/" in self.cell or self.cell.startswith("."):
            raise ValueError(f"cell names files, so it must not hold '/' nor start with '.', got {self.cell!r}")

    @property
    def name(self) -> str:
        """``<cell>__s<seed>``: the result file's and the checkpoint folder's name."""
        return f"{self.cell}__s{self.seed}"

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON data (what a Ray Tune config carries); :meth:`from_dict` reads it back."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunSpec:
        """The spec :meth:`to_dict` wrote; unknown keys are an error that names them."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"run spec has unknown key(s) {unknown}; valid keys: {sorted(known)}")
        return cls(**data)
