"""The model file: what :meth:`~caid_algo.common.base.BaseMARLAlgorithm.save` writes and ``load`` reads back.

The file (format 3) is one zip of data only; nothing in it is unpickled.

=====================  ===========================================================================
member                 content
=====================  ===========================================================================
``data.json``          ``format`` (``"caid_algo.model"``), ``format_version`` (3), ``class``,
                       ``hparams`` (constructor arguments), ``dims`` (network sizes), ``counters``,
                       ``env`` (task id and context settings, :mod:`~caid_algo.common.task_info`),
                       ``resume`` (``at_boundary``, ``n_envs``), ``versions``
``rng_states.json``    generator states (:mod:`~caid_algo.common.rng_state`): ``torch``, ``cuda``,
                       ``numpy``, ``python``, ``model`` (exploration), ``env`` (path -> state)
``parameters.pt``      ``torch.save({"online", "target", "optimizer"})``, read with
                       ``torch.load(weights_only=True)``
=====================  ===========================================================================

Versions: format 2 has the same members and is still read; a class maps an older file's
hyperparameters to this version's in ``_hparams_from_file`` (a format 2 RODE file may hold an
``n_role_clusters`` above the env's number of actions, which RODE then clipped without a word and
now refuses, so :meth:`RODE._hparams_from_file <caid_algo.rode.RODE._hparams_from_file>` reads it
as the ``min(n_role_clusters, n_actions)`` roles it trained with). Format 1 (before issue 12) held a
pickled ``resume.pkl``; it is refused, never unpickled.

:func:`load_model` checks the whole file before it changes anything the caller can see, in the
order this module defines the steps: the structure (:func:`read_model`), the generator states (on
scratch generators), the hyperparameters and the parameter shapes (on a probe model built on
torch's ``meta`` device, which allocates nothing, so a file that claims huge sizes costs nothing),
then it builds the model on the env and compares the task. Until it returns, a failure puts the
global generators back. The zip, JSON and atomic-write helpers are :mod:`caid_algo.common.files`.
"""

from __future__ import annotations

import io
import json
import warnings
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from pettingzoo import ParallelEnv

from caid_algo.common.checks import check_bool, check_optional_int
from caid_algo.common.files import ModelFileError, ZipReader, atomic_write, read_json, write_zip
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
from cmarl_envs.core.checks import shown as _shown

if TYPE_CHECKING:
    from caid_algo.common.base import BaseMARLAlgorithm

FORMAT = "caid_algo.model"
FORMAT_VERSION = 3
READ_VERSIONS = (2, 3)  # the formats load() reads; older hyperparameters pass through _hparams_from_file
MEMBERS = ("data.json", "rng_states.json", "parameters.pt")
#: the most each JSON member may hold (a model's is about 1 kB and 4 kB per env copy); parameters.pt is capped
#: by its stored size alone (:meth:`~caid_algo.common.files.ZipReader.read`)
MEMBER_LIMITS = {"data.json": 16 * 2**20, "rng_states.json": 64 * 2**20, "parameters.pt": None}
WHAT = f"a caid_algo model file ({FORMAT} format {FORMAT_VERSION}, written by save())"
_DATA_KEYS = {"format", "format_version", "class", "hparams", "dims", "counters", "env", "resume", "versions"}
_COUNTERS = ("num_timesteps", "n_episodes", "n_updates", "last_target_episode", "episodes_since_train")
_DIMS = ("n_agents", "obs_dim", "state_dim", "n_actions")
#: what ``env`` holds (:func:`~caid_algo.common.task_info.describe_env`), each key optional, each value may be null
_ENV_KEYS = {"id": str, "name": str, "kwargs": dict, "context": dict}


# ---------------------------------------------------------------------------------------------- write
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


def model_members(data: dict[str, Any], rng_states: dict[str, Any], parameters: dict[str, Any]) -> dict[str, bytes]:
    """The zip members of one model, in memory (so that a failure here writes nothing)."""
    params = io.BytesIO()
    torch.save(parameters, params)
    return {
        "data.json": json.dumps({"format": FORMAT, "format_version": FORMAT_VERSION, **data}, indent=2,
                                allow_nan=False).encode(),
        "rng_states.json": json.dumps(rng_states, allow_nan=False).encode(),
        "parameters.pt": params.getvalue(),
    }  # fmt: skip


# ---------------------------------------------------------------------------------------------- read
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


def read_model(path: str, expected_class: str) -> tuple[dict[str, Any], Any, dict[str, Any]]:
    """Read and check the structure of a model file.

    :return: ``data.json``, ``rng_states.json`` (checked later by
        :func:`~caid_algo.common.rng_state.check_states`) and ``parameters.pt``.
    :raises FileNotFoundError: if there is no file at ``path``.
    :raises ModelFileError: if it is not a model of this format and class.
    """
    with ZipReader(path, WHAT) as zf:
        names = zf.names
        if "resume.pkl" in names or ("data.json" in names and "rng_states.json" not in names):
            raise ModelFileError(
                f"{path}: written by caid_algo before format 2 (it holds a pickled resume.pkl, which "
                f"load() no longer reads because unpickling a file can run code); expected {WHAT}. Re-train, or load "
                "it with the caid_algo version that wrote it and save the parameters you need"
            )
        if sorted(names) != sorted(MEMBERS):
            raise ModelFileError(f"{path}: holds members {sorted(names)}, expected exactly {list(MEMBERS)} ({WHAT})")
        members = {name: zf.read(name, MEMBER_LIMITS[name]) for name in MEMBERS}
    data = _check_data(path, read_json(path, "data.json", members["data.json"]), expected_class)
    rng_states = read_json(path, "rng_states.json", members["rng_states.json"])
    try:
        params = torch.load(io.BytesIO(members["parameters.pt"]), map_location="cpu", weights_only=True)
    except Exception as e:  # weights_only refuses any pickled object other than tensors and plain containers
        raise ModelFileError(
            f"{path}: parameters.pt is not a weights-only torch file ({type(e).__name__}: {str(e)[:300]})"
        ) from None
    return data, rng_states, _check_parameters(path, params)


def _is_count(value: Any, low: int) -> bool:
    return type(value) is int and value >= low


def _check_data(path: str, data: Any, expected_class: str) -> dict[str, Any]:
    """The structure of ``data.json`` (values are checked again where they are used: hparams by the constructor)."""
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ModelFileError(f"{path}: data.json does not describe a caid_algo model; expected {WHAT}")
    version = data.get("format_version")
    if version not in READ_VERSIONS:
        raise ModelFileError(
            f"{path}: format_version {version!r}, expected one of {list(READ_VERSIONS)}"
            + (
                ": written by a newer caid_algo; load it with that version"
                if _is_count(version, FORMAT_VERSION)
                else ""
            )
        )
    missing = _DATA_KEYS - set(data)
    if missing:
        raise ModelFileError(f"{path}: data.json lacks {sorted(missing)}; expected {WHAT}")
    cls = data["class"]
    if cls != expected_class:
        hint = f"; use {cls}.load" if isinstance(cls, str) and cls.isidentifier() else ""
        raise ModelFileError(f"{path} holds a {cls!r} model, not {expected_class}{hint}")
    for key, names, low in (("dims", _DIMS, 1), ("counters", _COUNTERS, 0)):
        group = data[key]
        if not isinstance(group, dict) or set(group) != set(names) or not all(_is_count(group[n], low) for n in names):
            raise ModelFileError(f"{path}: data.json {key} must map exactly {list(names)} to integers >= {low}")
    if max(data["dims"].values()) > 2**31:
        raise ModelFileError(f"{path}: data.json dims {data['dims']} exceed 2**31")
    if not isinstance(data["hparams"], dict):
        raise ModelFileError(f"{path}: data.json hparams must be an object of constructor arguments")
    resume = data["resume"]
    if (not isinstance(resume, dict) or type(resume.get("at_boundary")) is not bool
            or not _is_count(resume.get("n_envs"), 1)):  # fmt: skip
        raise ModelFileError(f"{path}: data.json resume must be {{'at_boundary': bool, 'n_envs': int >= 1}}")
    env = data["env"]
    if env is not None and (
        not isinstance(env, dict) or not set(env) <= set(_ENV_KEYS)
        or not all(env.get(k) is None or isinstance(env[k], kind) for k, kind in _ENV_KEYS.items())
    ):  # fmt: skip
        expected = ", ".join(f"{k!r}: {kind.__name__} or null" for k, kind in _ENV_KEYS.items())
        raise ModelFileError(f"{path}: data.json env must be null or {{{expected}}}, got {_shown(env)}")
    versions = data["versions"]
    if not isinstance(versions, dict) or not all(isinstance(v, str) for v in versions.values()):
        raise ModelFileError(f"{path}: data.json versions must map package names to version strings")
    return data


def _check_parameters(path: str, params: Any) -> dict[str, Any]:
    if not isinstance(params, dict) or set(params) != {"online", "target", "optimizer"}:
        raise ModelFileError(f"{path}: parameters.pt must hold a dict of 'online', 'target' and 'optimizer'")
    for key in ("online", "target"):
        sd = params[key]
        if not isinstance(sd, dict) or not all(
            isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in sd.items()
        ):
            raise ModelFileError(f"{path}: parameters.pt {key} must map parameter names to tensors")
    if not isinstance(params["optimizer"], dict):
        raise ModelFileError(f"{path}: parameters.pt optimizer must be an optimiser state dict")
    return params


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


def _build(
    cls: type[BaseMARLAlgorithm], env: EnvLike | None, device: Any, dims: JointDims, hparams: dict[str, Any]
) -> BaseMARLAlgorithm:
    return cls(env, device=device, _dims=dims, **hparams)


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
