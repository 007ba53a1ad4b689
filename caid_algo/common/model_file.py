"""The model file (format 3): one zip of data only, nothing in it is unpickled.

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

Format 2 has the same members. It is still read: a format 2 RODE file may hold an
``n_role_clusters`` above the env's number of actions, which RODE then clipped without a word
(it now refuses it), so :meth:`RODE._hparams_from_file <caid_algo.rode.RODE._hparams_from_file>`
reads it as the ``min(n_role_clusters, n_actions)`` roles it trained with. Format 1 (before
issue 12) held a pickled ``resume.pkl``; it is refused, never unpickled.
"""

from __future__ import annotations

import io
import json
from typing import Any

import torch

from caid_algo.common.files import ModelFileError, ZipReader, read_json
from cmarl_envs.core.checks import shown as _shown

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
