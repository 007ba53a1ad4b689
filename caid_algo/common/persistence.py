"""``save`` and ``load`` of a model: what goes into the file (:mod:`~caid_algo.common.model_file`) and back.

``load`` checks the whole file before it changes anything the caller can see: the structure
(:func:`~caid_algo.common.model_file.read_model`), the generator states (on scratch generators),
the hyperparameters and the parameter shapes (on a probe model built on torch's ``meta`` device,
which allocates nothing, so a file that claims huge sizes costs nothing), then builds the model
on the env and compares the task. Until it returns, a failure puts the global generators back.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from pettingzoo import ParallelEnv

from caid_algo.common.checks import check_bool, check_optional_int
from caid_algo.common.files import ModelFileError, atomic_write, write_zip
from caid_algo.common.model_file import model_members, read_model
from caid_algo.common.rng_state import (
    RNGStateError,
    bit_generator,
    check_states,
    env_rng_states,
    global_states,
    global_states_kept_on_error,
    set_global_states,
    to_json,
)
from caid_algo.common.runner import EnvLike, JointDims
from caid_algo.common.task_info import task_differences
from caid_algo.version import __version__

if TYPE_CHECKING:
    from caid_algo.common.base import BaseMARLAlgorithm


def save_model(model: BaseMARLAlgorithm, path: str) -> None:
    """Write ``model`` to ``path`` atomically (the previous file survives an interrupted save)."""
    runner = model.runner
    data = {
        "class": type(model).__name__, "hparams": model.hparams, "dims": model.dims.__dict__,
        "counters": {"num_timesteps": model.num_timesteps, "n_episodes": model.n_episodes,
                     "n_updates": model.n_updates, **model._loop_counters()},
        "env": model.env_description,
        "resume": {"at_boundary": runner is not None and bool(runner._resetting.all()),
                   "n_envs": model.env.num_envs if model.env is not None else model.n_envs},
        "versions": {"caid_algo": __version__, "torch": torch.__version__,
                     "stable_baselines3": stable_baselines3.__version__, "numpy": np.__version__},
    }  # fmt: skip
    rng_states = {
        **global_states(),
        "model": to_json(model.rng.bit_generator.state),
        "env": env_rng_states(model.env) if model.env is not None else {},
    }
    parameters = {"online": model.online.state_dict(), "target": model.target.state_dict(),
                  "optimizer": model.optimizer.state_dict()}  # fmt: skip
    members = model_members(data, rng_states, parameters)  # all in memory first: a failure here writes nothing
    atomic_write(path, lambda f: write_zip(f, members))


def _build(
    cls: type[BaseMARLAlgorithm], env: EnvLike | None, device: Any, dims: JointDims, hparams: dict[str, Any]
) -> BaseMARLAlgorithm:
    return cls(env, device=device, _dims=dims, **hparams)


def _probe(cls: type[BaseMARLAlgorithm], path: str, dims: JointDims, hparams: dict[str, Any]) -> BaseMARLAlgorithm:
    """The saved model's networks on the ``meta`` device: its hyperparameters checked, its shapes, no memory."""
    try:
        with torch.device("meta"):
            return _build(cls, None, "meta", dims, hparams)
    except Exception as e:  # the constructor's argument checks, an unknown argument, sizes torch refuses
        raise ModelFileError(
            f"{path}: the saved hyperparameters and dims do not build a {cls.__name__}: {type(e).__name__}: {e}"
        ) from None


def _check_state_dict(path: str, what: str, saved: dict[str, torch.Tensor], expected: dict[str, Any]) -> None:
    if set(saved) != set(expected):
        missing, extra = sorted(set(expected) - set(saved))[:5], sorted(set(saved) - set(expected))[:5]
        raise ModelFileError(f"{path}: parameters.pt {what} does not fit the model (missing {missing}, extra {extra})")
    for k, t in saved.items():
        e = expected[k]
        if t.shape != e.shape or t.dtype != e.dtype:
            got, want = f"{t.dtype} {tuple(t.shape)}", f"{e.dtype} {tuple(e.shape)}"
            raise ModelFileError(f"{path}: parameters.pt {what}[{k!r}] is {got}, expected {want}")
        if t.is_floating_point() and not torch.isfinite(t).all():
            raise ModelFileError(f"{path}: parameters.pt {what}[{k!r}] holds NaN or infinite values")


def _check_optimizer(path: str, saved: dict[str, Any], probe: torch.optim.Optimizer) -> None:
    """Adam's state must match the parameters: torch casts it on load but never checks its shapes."""
    params = [p for g in probe.param_groups for p in g["params"]]
    expected_groups = probe.state_dict()["param_groups"]
    groups, state = saved.get("param_groups"), saved.get("state")
    if set(saved) != {"state", "param_groups"} or not isinstance(groups, list) or not isinstance(state, dict):
        raise ModelFileError(f"{path}: parameters.pt optimizer must be {{'state': ..., 'param_groups': [...]}}")
    if len(groups) != len(expected_groups) or not all(
        isinstance(g, dict) and set(g) == set(e) and g["params"] == e["params"] for g, e in zip(groups, expected_groups)
    ):
        raise ModelFileError(f"{path}: parameters.pt optimizer param_groups do not fit the model's parameters")
    for g in groups:
        for key, value in g.items():
            numbers = value if isinstance(value, list | tuple) and key != "params" else [value]
            if any(isinstance(x, float) and not np.isfinite(x) for x in numbers):
                raise ModelFileError(f"{path}: parameters.pt optimizer {key}={value!r} is not finite")
    for idx, entry in state.items():
        if type(idx) is not int or not 0 <= idx < len(params) or not isinstance(entry, dict):
            raise ModelFileError(f"{path}: parameters.pt optimizer state key {idx!r} is not a parameter index")
        for key, t in entry.items():
            if not isinstance(t, torch.Tensor) or (t.ndim > 0 and t.shape != params[idx].shape):
                raise ModelFileError(
                    f"{path}: parameters.pt optimizer state[{idx}][{key!r}] does not match parameter shape "
                    f"{tuple(params[idx].shape)}"
                )


def _check_task(path: str, saved: Any, model: BaseMARLAlgorithm, allow_other_task: bool) -> None:
    task, settings = task_differences(saved, model.env_description or {})
    if task and not allow_other_task:
        raise ValueError(
            f"{path} was trained on another task ({'; '.join(task)}). The spaces match, so it would run, but it "
            "learnt nothing about this task: pass allow_other_task=True to load it anyway"
        )
    if task:
        warnings.warn(f"{path}: loaded onto another task ({'; '.join(task)}), as allowed", UserWarning, stacklevel=3)
    if settings:
        warnings.warn(
            f"{path}: the env's settings differ from training ({'; '.join(settings)}); expected when evaluating "
            "out of distribution, a mistake when resuming training",
            UserWarning,
            stacklevel=3,
        )


def _n_envs_for(env: EnvLike | None, n_envs: Any, hparams: dict[str, Any]) -> dict[str, Any]:
    """The hyperparameters with ``n_envs`` fitted to the env: 1 for a single env instance unless told otherwise.

    A changed ``n_envs`` keeps the saved training cadence (``train_every_episodes``, which
    defaults to ``n_envs``), so a model trained on 8 envs still trains every 8 episodes on 1.
    """
    n_envs = check_optional_int("n_envs", n_envs, low=1)
    if n_envs is None and isinstance(env, ParallelEnv | gym.Env):  # one instance cannot run several episodes
        n_envs = 1
    saved = hparams.get("n_envs")
    if n_envs is None or n_envs == saved:
        return hparams
    out = {**hparams, "n_envs": n_envs}
    if out.get("train_every_episodes") is None:
        out["train_every_episodes"] = saved
    return out


def load_model(
    cls: type[BaseMARLAlgorithm],
    path: str,
    env: EnvLike | None,
    device: Any,
    n_envs: Any = None,
    allow_other_task: Any = False,
) -> BaseMARLAlgorithm:
    """Rebuild a model that :func:`save_model` wrote (see :meth:`BaseMARLAlgorithm.load`)."""
    allow_other_task = check_bool("allow_other_task", allow_other_task)
    data, raw_states, params = read_model(path, cls.__name__)
    try:
        states = check_states(raw_states, f"{path}: rng_states.json")
    except RNGStateError as e:
        raise ModelFileError(str(e)) from None
    dims = JointDims(**data["dims"])
    hparams = _n_envs_for(env, n_envs, cls._hparams_from_file(data["hparams"], dims, data["format_version"]))
    with global_states_kept_on_error():
        probe = _probe(cls, path, dims, hparams)
        _check_state_dict(path, "online", params["online"], probe.online.state_dict())
        _check_state_dict(path, "target", params["target"], probe.target.state_dict())
        _check_optimizer(path, params["optimizer"], probe.optimizer)
        model = _build(cls, env, device, dims, hparams)
        if model.dims != dims:
            raise ValueError(f"env spaces {model.dims} do not match the saved model's {dims}")
        if model.env is not None:
            _check_task(path, data["env"], model, allow_other_task)
        else:
            model.env_description = data["env"]
        model.online.load_state_dict(params["online"])
        model.target.load_state_dict(params["target"])
        model.optimizer.load_state_dict(params["optimizer"])
        c = data["counters"]
        model.num_timesteps, model.n_episodes, model.n_updates = c["num_timesteps"], c["n_episodes"], c["n_updates"]
        model._set_loop_counters({k: v for k, v in c.items() if k not in ("num_timesteps", "n_episodes", "n_updates")})
        try:
            set_global_states(states)
        except RNGStateError as e:
            raise ModelFileError(f"{path}: {e}") from None
        model.rng = np.random.Generator(bit_generator(states["model"], "model"))
        model._resume = {**data["resume"], "env_rngs": states["env"]}
    return model
