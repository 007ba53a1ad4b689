"""Argument checks for the public entry points: one style of error everywhere.

Every check either returns the value (as the plain Python type, so that it can be saved as
JSON) or raises ``TypeError`` (the wrong kind of value) or ``ValueError`` (the right kind, out
of range), with a message of the form ``name must be <expected>, got <value>``. Nothing is coerced: a float
is never rounded to an integer, a string is never read as a number or a boolean.

>>> check_int("batch_size", 32, low=1)
32
>>> check_int("batch_size", 0, low=1)
Traceback (most recent call last):
...
ValueError: batch_size must be an integer >= 1, got 0
"""

from __future__ import annotations

import difflib
import math
import os
from collections.abc import Collection, Mapping
from typing import Any

import numpy as np
import torch

# the torch-free rules are the envs' own (one message style across the two packages)
from cmarl_envs.core.checks import bounds_text, check_bool, check_int, check_optional_int, is_integer, is_real
from cmarl_envs.core.checks import shown as _shown

__all__ = [
    "check_array",
    "check_bool",
    "check_callback",
    "check_choice",
    "check_device",
    "check_int",
    "check_keys",
    "check_optional_bool",
    "check_optional_int",
    "check_optional_path",
    "check_path",
    "check_real",
    "check_seed",
    "check_shape",
    "is_integer",
]


def check_real(
    name: str,
    value: Any,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """A finite real number in ``[low, high]`` (``(low`` / ``high)`` when open); integers are real numbers too.

    :raises TypeError: for bools, strings, complex numbers and other non-reals.
    :raises ValueError: for NaN, infinities and values outside the bounds.
    """
    bounds = bounds_text(low, high, low_open, high_open)
    if not is_real(value):
        raise TypeError(f"{name} must be a finite number{bounds}, got {_shown(value)} ({type(value).__name__})")
    value = float(value)
    below = low is not None and (value <= low if low_open else value < low)
    above = high is not None and (value >= high if high_open else value > high)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number{bounds}, got {value}")
    if below or above:
        raise ValueError(f"{name} must be{bounds}, got {value}")
    return value


def check_optional_bool(name: str, value: Any) -> bool | None:
    """None, or a boolean as :func:`check_bool` wants it."""
    return None if value is None else check_bool(name, value)


def check_choice(name: str, value: Any, choices: Collection[str]) -> str:
    """One of ``choices`` (strings); anything else, unhashable values included, is a ``ValueError``."""
    if not isinstance(value, str) or value not in choices:
        kind = "" if isinstance(value, str) else f" ({type(value).__name__})"
        raise ValueError(f"{name} must be one of {sorted(choices)}, got {_shown(value)}{kind}")
    return value


def check_path(name: str, value: Any) -> str:
    """A file path: a non-empty ``str`` or ``os.PathLike`` of one (None would be written as ``./None``)."""
    if not isinstance(value, str | os.PathLike):
        raise TypeError(
            f"{name} must be a file path (str or os.PathLike), got {_shown(value)} ({type(value).__name__})"
        )
    path = os.fspath(value)
    if not isinstance(path, str) or not path or path.endswith(os.sep):
        raise ValueError(
            f"{name} must be the path of a file (not empty, not ending in a separator), got {_shown(value)}"
        )
    return path


def check_optional_path(name: str, value: Any) -> str | None:
    """None, or a path as :func:`check_path` wants it (a folder is allowed: log folders)."""
    if value is None:
        return None
    if not isinstance(value, str | os.PathLike) or not isinstance(os.fspath(value), str) or not os.fspath(value):
        raise TypeError(f"{name} must be None or a non-empty path (str or os.PathLike), got {_shown(value)}")
    return os.fspath(value)


def check_seed(name: str, value: Any) -> int | None:
    """None or an integer in ``[0, 2**32 - 1]`` (what numpy's global seeding accepts)."""
    return check_optional_int(name, value, low=0, high=2**32 - 1)


def check_device(name: str, value: Any) -> str | torch.device:
    """``"auto"`` (CUDA where present, else the CPU), a ``torch.device`` or a string torch reads as one.

    A CUDA (or MPS) device must exist on this machine: SB3 would put the networks on the CPU
    without a word where CUDA is missing, and a run asked for on the GPU would train slowly
    unnoticed. ``"meta"`` (a probe that allocates nothing) is accepted.
    """
    if isinstance(value, str) and value == "auto":
        return value
    if not isinstance(value, str | torch.device):
        raise TypeError(f"{name} must be 'auto', a device string or a torch.device, got {_shown(value)}")
    try:
        device = torch.device(value)
    except (RuntimeError, ValueError, TypeError) as e:  # torch's own parse error; say it in our words
        raise ValueError(f"{name} must be 'auto', 'cpu', 'cuda' or 'cuda:<index>', got {value!r} ({e})") from None
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise ValueError(
                f"{name}={_shown(value)}, but this machine has no CUDA device (torch {torch.__version__}, CUDA "
                f"build {torch.version.cuda}); pass 'auto' (CUDA where present, else the CPU) or 'cpu'"
            )
        if device.index is not None and device.index >= count:
            raise ValueError(f"{name}={_shown(value)}, but this machine has {count} CUDA device(s): 0 to {count - 1}")
    if device.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"{name}={_shown(value)}, but MPS is not available on this machine; pass 'auto' or 'cpu'")
    return value


def check_callback(name: str, value: Any) -> Any:
    """What SB3's ``learn(callback=...)`` takes: None, a ``BaseCallback``, a list of them, or a callable
    ``(locals, globals) -> bool``.

    Checked up front: SB3 wraps anything else as it comes and fails at the first step (a string is
    "not callable"), or deep inside ``CallbackList`` (an ``int`` has no ``init_callback``).
    """
    from stable_baselines3.common.callbacks import BaseCallback

    expected = "None, a BaseCallback, a list of BaseCallback or a callable (locals, globals) -> bool"
    if isinstance(value, list):
        for i, item in enumerate(value):
            if not isinstance(item, BaseCallback):
                raise TypeError(
                    f"{name}[{i}] must be a BaseCallback (a list holds callbacks only), got {_shown(item)} "
                    f"({type(item).__name__})"
                )
    elif value is not None and not isinstance(value, BaseCallback) and not callable(value):
        raise TypeError(f"{name} must be {expected}, got {_shown(value)} ({type(value).__name__})")
    return value


def check_keys(name: str, mapping: Any, allowed: Collection[str]) -> dict[str, Any]:
    """A dict whose keys are all in ``allowed`` (a misspelt key is an error that lists the valid ones)."""
    if not isinstance(mapping, Mapping):
        raise TypeError(f"{name} must be a dict with keys among {sorted(allowed)}, got {_shown(mapping)}")
    unknown = [k for k in mapping if k not in allowed]
    if unknown:
        names = [str(k) for k in allowed]
        guesses = {k: difflib.get_close_matches(str(k), names, n=1) for k in unknown}
        hint = "; ".join(f"{k!r}: did you mean {g[0]!r}?" for k, g in guesses.items() if g)
        raise ValueError(f"{name} has unknown key(s) {unknown}{f' ({hint})' if hint else ''}; "
                         f"valid keys: {sorted(allowed)}")  # fmt: skip
    return dict(mapping)


def check_array(
    name: str, value: Any, *, ndims: Collection[int], kinds: str = "biuf", finite: bool = False
) -> np.ndarray:
    """A numeric array (anything ``np.asarray`` reads without copying objects) of one of ``ndims`` dimensions.

    :param kinds: the accepted numpy dtype kinds (``b`` bool, ``i``/``u`` integers, ``f`` floats).
    :param finite: refuse NaN and infinities.
    """
    try:
        array = np.asarray(value)
    except (ValueError, TypeError) as e:  # ragged nested lists
        raise ValueError(f"{name} must be a numeric array, got {_shown(value)} ({e})") from None
    if array.dtype.kind not in kinds:
        raise TypeError(f"{name} must be a numeric array (dtype kind in {kinds!r}), got dtype {array.dtype}")
    if array.ndim not in ndims:
        dims = " or ".join(map(str, sorted(ndims)))
        raise ValueError(f"{name} must be an array of {dims} dimensions, got shape {array.shape}")
    if finite and array.dtype.kind == "f" and not np.isfinite(array).all():
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise ValueError(f"{name} must hold finite values, got {array[bad]} at index {bad}")
    return array


def check_shape(name: str, array: np.ndarray, expected: tuple[int, ...], meaning: str) -> None:
    """``array.shape == expected``; ``meaning`` says what the axes are (``"[B, n, obs_dim]"``)."""
    if array.shape != expected:
        raise ValueError(f"{name} must have shape {expected} ({meaning}), got {array.shape}")
