"""What ``python -m caid_algo.train`` and ``python -m caid_algo.sweep`` parse alike: RL Zoo's ``key:value`` options,
a YAML or JSON file of hyperparameters, and hyperparameter names checked against the algorithm.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import json
from pathlib import Path
from typing import Any

import caid_algo

#: constructor arguments that are no hyperparameters: the run sets them (env, seed, device, logging)
NOT_HYPERPARAMS = ("self", "env", "seed", "device", "tensorboard_log", "verbose", "_dims")


def parse_value(text: str) -> Any:
    """A command-line value: JSON (``0.001``, ``true``, ``[1, 2]``), else a Python literal, else the text."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    try:
        return ast.literal_eval(text)  # True, None, tuples: literals only, never code
    except (ValueError, SyntaxError):
        return text


class StoreDict(argparse.Action):
    """RL Zoo's ``--hyperparams learning_rate:0.001 batch_size:32``: ``key:value`` items into one dict."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:  # fmt: skip
        out: dict[str, Any] = {}
        for item in values:
            key, sep, value = item.partition(":")
            if not sep or not key:
                parser.error(f"argument {option_string}: expected key:value items, got {item!r}")
            out[key] = parse_value(value)
        setattr(namespace, self.dest, out)


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1 (``1_000_000`` and ``1e6`` spelt as integers are accepted)."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    """An argparse type: an integer >= 0."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return value


def _int(text: str) -> int:
    try:
        number = float(text.replace("_", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if not number.is_integer():
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}")
    return int(number)


def load_conf(path: Path, env_id: str) -> dict[str, Any]:
    """Hyperparameters from a YAML (``.yml``/``.yaml``, needs PyYAML) or JSON file.

    As in RL Zoo, the file may map env ids to hyperparameter dicts (the entry of ``env_id`` is
    taken, else ``default``); a file of plain hyperparameters applies to every env. Besides the
    algorithm's arguments, an entry may set ``n_timesteps``, ``n_envs`` and ``env_kwargs``.

    :raises ValueError: for a missing or unreadable file, or one that is not a mapping.
    """
    if not path.is_file():
        raise ValueError(f"--conf-file {str(path)!r}: no such file")
    text = path.read_text()
    if path.suffix in (".yml", ".yaml"):
        try:
            import yaml
        except ImportError:
            raise ValueError(f"--conf-file {str(path)!r}: reading YAML needs PyYAML (pip install pyyaml)") from None
        data = yaml.safe_load(text)
    else:
        data = json.loads(text)
    if not isinstance(data, dict):
        raise ValueError(f"--conf-file {str(path)!r} must hold a mapping of hyperparameters, got {type(data).__name__}")
    if env_id in data or "default" in data:
        data = data.get(env_id, data.get("default"))
    if not isinstance(data, dict):
        raise ValueError(f"--conf-file {str(path)!r}: the entry for {env_id!r} must be a mapping")
    return dict(data)


def hyperparam_names(algo: str) -> list[str]:
    """The constructor arguments of ``algo`` that a run may set (its hyperparameters)."""
    params = inspect.signature(getattr(caid_algo, algo).__init__).parameters
    return [p for p in params if p not in NOT_HYPERPARAMS and params[p].kind is not inspect.Parameter.VAR_KEYWORD]


def check_hyperparam_names(algo: str, hyperparams: dict[str, Any], option: str = "--hyperparams") -> None:
    """:raises ValueError: naming the option and each unknown hyperparameter, with the valid ones."""
    valid = hyperparam_names(algo)
    unknown = [k for k in hyperparams if k not in valid]
    if unknown:
        raise ValueError(f"{option}: unknown hyperparameter(s) {unknown} for {algo}; valid: {sorted(valid)}")


def split_run_settings(hyperparams: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split RL Zoo's run settings (``n_timesteps``, ``n_envs``, ``env_kwargs``) from the algorithm's arguments."""
    algo_kwargs = dict(hyperparams)
    run = {k: algo_kwargs.pop(k) for k in ("n_timesteps", "n_envs", "env_kwargs") if k in algo_kwargs}
    return run, algo_kwargs
