"""Argument checks for the envs' public entry points: one style of error everywhere.

Every check either returns the value (as the plain Python type) or raises ``TypeError`` (the
wrong kind of value) or ``ValueError`` (the right kind, out of range), with a message of the
form ``name must be <expected>, got <value>``. Nothing is coerced: a float is never rounded
to an integer, a string is never read as a number or a boolean; numpy integers, floats and
booleans count as their Python kinds.

The same rules as ``caid_algo.common.checks`` (which needs torch); ``cmarl_envs`` must import
without torch or ``caid_algo``, so the few checks the envs need live here.

>>> check_int("num_envs", 4, low=1)
4
>>> check_int("num_envs", 2.5, low=1)
Traceback (most recent call last):
...
TypeError: num_envs must be an integer >= 1, got 2.5 (float)
"""

from __future__ import annotations

import math
import numbers
import warnings
from collections.abc import Collection, Mapping
from typing import Any

import numpy as np


def shown(value: Any) -> str:
    """The value as an error message shows it (long reprs cut, so that a huge array stays readable)."""
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def is_integer(value: Any) -> bool:
    """Whether ``value`` is an integer: ``int`` or a numpy integer, never ``bool`` (nor ``np.bool_``)."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool | np.bool_)


def is_real(value: Any) -> bool:
    """Whether ``value`` is a real number (int, float, numpy int/float), never a bool, string or complex."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def bounds_text(low: float | None, high: float | None, low_open: bool = False, high_open: bool = False) -> str:
    """The range part of a message: `` in [low, high]``, `` >= low``, `` < high`` (open bounds with ``*_open``)."""
    if low is not None and high is not None:
        return f" in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
    if low is not None:
        return f" {'>' if low_open else '>='} {low}"
    if high is not None:
        return f" {'<' if high_open else '<='} {high}"
    return ""


def check_int(name: str, value: Any, *, low: int | None = None, high: int | None = None) -> int:
    """An integer in ``[low, high]`` (either bound optional).

    :raises TypeError: for anything but ``int`` or a numpy integer (``bool`` and floats included).
    :raises ValueError: outside the bounds.
    """
    expected = "an integer" + bounds_text(low, high)
    if not is_integer(value):
        raise TypeError(f"{name} must be {expected}, got {shown(value)} ({type(value).__name__})")
    value = int(value)
    if (low is not None and value < low) or (high is not None and value > high):
        raise ValueError(f"{name} must be {expected}, got {value}")
    return value


def check_optional_int(name: str, value: Any, *, low: int | None = None, high: int | None = None) -> int | None:
    """None, or an integer as :func:`check_int` wants it."""
    return None if value is None else check_int(name, value, low=low, high=high)


def check_real(name: str, value: Any, *, low: float | None = None, high: float | None = None) -> float:
    """A finite real number in ``[low, high]``; integers are real numbers too.

    :raises TypeError: for bools, strings, complex numbers and other non-reals.
    :raises ValueError: for NaN, infinities and values outside the bounds.
    """
    bounds = bounds_text(low, high)
    if not is_real(value):
        raise TypeError(f"{name} must be a finite number{bounds}, got {shown(value)} ({type(value).__name__})")
    value = float(value)
    if not math.isfinite(value) or (low is not None and value < low) or (high is not None and value > high):
        raise ValueError(f"{name} must be a finite number{bounds}, got {value}")
    return value


def check_bool(name: str, value: Any) -> bool:
    """``True`` or ``False`` (``np.bool_`` too); ``0``, ``1``, ``"no"`` and None are refused."""
    if not isinstance(value, bool | np.bool_):
        raise TypeError(f"{name} must be True or False, got {shown(value)} ({type(value).__name__})")
    return bool(value)


def check_choice(name: str, value: Any, choices: Collection[str]) -> str:
    """One of ``choices`` (strings); anything else, unhashable values included, is a ``ValueError``."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name}={shown(value)}: expected one of {list(choices)}")
    return value


def check_seed(name: str, value: Any) -> int | None:
    """None or an integer >= 0 (what Gymnasium's seeding accepts); ``1.9``, ``"1"`` and ``True`` are refused."""
    return check_optional_int(name, value, low=0)


def check_optional_mapping(name: str, value: Any) -> Mapping[Any, Any] | None:
    """None or a dict (any ``Mapping``)."""
    if value is not None and not isinstance(value, Mapping):
        raise TypeError(f"{name} must be None or a dict, got {shown(value)} ({type(value).__name__})")
    return value


def check_options(
    name: str, value: Any, known: Collection[str], ignored: Mapping[str, str] | None = None
) -> dict[str, Any]:
    """None (read as ``{}``) or a dict whose keys are all in ``known``.

    ``reset(options=...)`` takes a few named keys; a typo (``"contxt"``) must not be ignored,
    which would silently give a random episode instead of the one asked for.

    :param ignored: keys that a convention passes although they mean nothing here, with the
        reason: each is dropped with a ``UserWarning`` that gives the reason.
    :return: the options, a new dict without the ``ignored`` keys.
    :raises TypeError: for anything but None or a dict.
    :raises ValueError: for a key not in ``known`` nor ``ignored``, naming the known ones.
    """
    options = check_optional_mapping(name, value)
    if options is None:
        return {}
    ignored = ignored or {}
    unknown = [k for k in options if not isinstance(k, str) or (k not in known and k not in ignored)]
    if unknown:
        raise ValueError(
            f"{name} has unknown key(s) {', '.join(shown(k) for k in unknown)}: expected keys among {sorted(known)}"
        )
    for key in options:
        if key in ignored:
            warnings.warn(f"{name}[{key!r}] is ignored: {ignored[key]}", UserWarning, stacklevel=3)
    return {k: v for k, v in options.items() if k not in ignored}
