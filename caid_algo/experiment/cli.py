"""What ``python -m caid_algo.train`` and ``python -m caid_algo.sweep`` parse alike: RL Zoo's ``key:value`` options,
a YAML or JSON file of hyperparameters, hyperparameter names checked against the algorithm, the folders written
to, and a run built once before it starts (so that every mistake is a usage error that names its option).
"""

from __future__ import annotations

import argparse
import ast
import inspect
import json
import math
import os
from pathlib import Path
from typing import Any

import caid_algo
from caid_algo.experiment.spec import ALGOS, RunSpec

#: the largest seed a run takes (the models seed numpy's global generator, which takes 32 bits)
SEED_MAX = 2**32 - 1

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


def restart_count(text: str) -> int:
    """An argparse type: how often a trial may restart, an integer >= 0, or -1 for without limit (Ray Tune's)."""
    value = _int(text)
    if value < -1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, or -1 (without limit), got {text!r}")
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
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"--conf-file {str(path)!r} cannot be read: {err}") from None
    if path.suffix in (".yml", ".yaml"):
        try:
            import yaml
        except ImportError:
            raise ValueError(f"--conf-file {str(path)!r}: reading YAML needs PyYAML (pip install pyyaml)") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as err:  # the parser's message has the line and column
            raise ValueError(f"--conf-file {str(path)!r} is not valid YAML: {' '.join(str(err).split())}") from None
    else:
        try:
            data = json.loads(text)
        except (json.JSONDecodeError, RecursionError) as err:
            raise ValueError(
                f"--conf-file {str(path)!r} is not valid JSON ({err}); a YAML file needs the suffix .yml or .yaml"
            ) from None
    if not isinstance(data, dict):
        raise ValueError(f"--conf-file {str(path)!r} must hold a mapping of hyperparameters, got {type(data).__name__}")
    if env_id in data or "default" in data:
        data = data.get(env_id, data.get("default"))
    if not isinstance(data, dict):
        raise ValueError(f"--conf-file {str(path)!r}: the entry for {env_id!r} must be a mapping")
    return dict(data)


def hyperparam_names(algo: str) -> list[str]:
    """The constructor arguments of ``algo`` that a run may set (its hyperparameters).

    A subclass passes ``**kwargs`` on to its base (CAID's mixer and modes, then QMIX's learning rate,
    batch size, ...): the names of every constructor along that chain, as the Python API takes them.
    """
    names: list[str] = []
    for cls in getattr(caid_algo, algo).__mro__:
        if "__init__" not in vars(cls):
            continue
        params = inspect.signature(vars(cls)["__init__"]).parameters.values()
        names += [p.name for p in params if p.name not in NOT_HYPERPARAMS and p.name not in names
                  and p.kind not in (inspect.Parameter.VAR_KEYWORD, inspect.Parameter.VAR_POSITIONAL)]  # fmt: skip
        if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
            break  # this constructor takes no more: the chain ends here
    return names


def check_hyperparam_names(algo: str, hyperparams: dict[str, Any], option: str = "--hyperparams") -> None:
    """:raises ValueError: naming the option and each unknown hyperparameter, with the valid ones."""
    valid = hyperparam_names(algo)
    unknown = [k for k in hyperparams if k not in valid]
    if unknown:
        raise ValueError(f"{option}: unknown hyperparameter(s) {unknown} for {algo}; valid: {sorted(valid)}")


def split_run_settings(
    hyperparams: dict[str, Any], option: str = "--hyperparams"
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split RL Zoo's run settings (``n_timesteps``, ``n_envs``, ``env_kwargs``) from the algorithm's arguments.

    :param option: where the hyperparameters came from, for the errors.
    :raises TypeError: for ``env_kwargs`` that is not a mapping of argument names.
    """
    algo_kwargs = dict(hyperparams)
    run = {k: algo_kwargs.pop(k) for k in ("n_timesteps", "n_envs", "env_kwargs") if k in algo_kwargs}
    steps = run.get("n_timesteps")
    if isinstance(steps, float) and steps.is_integer():  # RL Zoo's YAML writes n_timesteps: !!float 1e6
        run["n_timesteps"] = int(steps)
    env_kwargs = run.get("env_kwargs", {})
    if not isinstance(env_kwargs, dict) or not all(isinstance(k, str) for k in env_kwargs):
        raise TypeError(
            f"{option}: env_kwargs must be a mapping of env argument names to values (e.g. "
            f'env_kwargs:{{"max_cycles":100}}), got {env_kwargs!r} ({type(env_kwargs).__name__})'
        )
    return run, algo_kwargs


def algo_name(text: str) -> str:
    """An argparse type: an algorithm of :data:`~caid_algo.experiment.spec.ALGOS` in any case (RL Zoo's ``qmix``)."""
    by_lower = {a.lower(): a for a in ALGOS}
    return by_lower.get(text.lower(), text)  # an unknown name stays as typed, for argparse's "invalid choice"


def seed_int(text: str) -> int:
    """An argparse type: a seed, an integer in ``[0, 2**32 - 1]`` (what the models and numpy accept)."""
    value = _int(text)
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, {SEED_MAX}], got {text!r}")
    return value


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    value = _float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return value


def nonnegative_float(text: str) -> float:
    """An argparse type: a finite number >= 0."""
    value = _float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text!r}")
    return value


def _float(text: str) -> float:
    try:
        value = float(text.replace("_", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def check_folder(option: str, folder: str | os.PathLike[str]) -> None:
    """A folder the run can create and write in: its nearest existing ancestor is a writable folder.

    :raises ValueError: naming the option, where a file stands in the way or the folder cannot be written.
    """
    path = Path(folder).absolute()
    existing = next(p for p in (path, *path.parents) if p.exists())
    if not existing.is_dir():
        where = "is a file" if existing == path else f"lies under the file {str(existing)!r}"
        raise ValueError(f"{option} {str(folder)!r} {where}, not a folder: choose another {option}")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {str(folder)!r}: {str(existing)!r} cannot be written to (permissions)")


def check_buildable(spec: RunSpec, env_option: str = "--env / --env-kwargs",
                    hp_option: str = "--hyperparams") -> None:  # fmt: skip
    """Build the run's env (one copy) and its model once, so that a bad env id, env kwarg or hyperparameter fails now.

    :param env_option: how the errors name the options that set the env.
    :param hp_option: how the errors name the options that set the hyperparameters.
    :raises ValueError: naming the options at fault.
    """
    from caid_algo.experiment.run import make_vec

    try:
        env = make_vec(spec, "train", 1)
    except Exception as err:  # gymnasium's unknown id, the env's own checks of its kwargs
        what = f"{env_option} ({spec.env_id!r}, {spec.env_kwargs})"
        raise ValueError(f"{what}: {type(err).__name__}: {err}") from None
    try:
        # no seed: a seeded model would reseed the global generators before the run builds its envs (RunSpec checks it)
        getattr(caid_algo, spec.algo)(env, device="cpu", **{**spec.algo_kwargs, "n_envs": 1})
    except (TypeError, ValueError) as err:
        raise ValueError(f"{hp_option}: {err}") from None
    finally:
        env.close()
