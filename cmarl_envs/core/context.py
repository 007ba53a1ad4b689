"""Context features, their train/test distributions, and CARL-style context selection.

A task declares its features once as :class:`ContextFeature` objects. Bounds
(``low``/``high``) say what the simulator accepts; the ``train`` range says what the
``"train"`` distribution samples; the ``"test"`` distribution samples the rest of the
bounds, so the two splits are disjoint by construction.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from gymnasium import spaces

from cmarl_envs.core.checks import check_choice, check_optional_mapping, is_real, shown

Distribution = Literal["train", "test"]
DISTRIBUTIONS: tuple[str, ...] = ("train", "test")
SELECTORS: tuple[str, ...] = ("round_robin", "random", "static")


@dataclass(frozen=True)
class ContextFeature:
    """One context feature of a task: its bounds, default, train range and unit.

    :param name: snake_case name, the key in ``env.context``.
    :param default: the value of the task's default (VMAS) configuration.
    :param low: smallest value the simulator accepts.
    :param high: largest value the simulator accepts.
    :param train: ``(lo, hi)`` range of the ``"train"`` distribution; ``"test"`` samples
        ``[low, lo)`` and ``(hi, high]``.
    :param unit: physical unit, for documentation.
    :param description: one line for the docs.
    :param size: ``None`` for a scalar; ``k`` for one independent value per entity.
    :param per_agent: the ``size`` entities are the agents (each sees only its own entry).
    :param integer: the feature takes integer values.
    """

    name: str
    default: float
    low: float
    high: float
    train: tuple[float, float]
    unit: str = ""
    description: str = ""
    size: int | None = None
    per_agent: bool = False
    integer: bool = False
    test: tuple[tuple[float, float], ...] = field(init=False)

    def __post_init__(self) -> None:
        lo, hi = self.train
        if not self.low <= lo <= hi <= self.high:
            raise ValueError(
                f"context feature {self.name!r}: train range {self.train} must lie inside "
                f"the bounds [{self.low}, {self.high}]"
            )
        if not self.low <= self.default <= self.high:
            raise ValueError(f"context feature {self.name!r}: default {self.default} is out of bounds")
        step = 1 if self.integer else 0
        bands = [(self.low, lo - step), (hi + step, self.high)]
        test = tuple((a, b) for a, b in bands if (b >= a if self.integer else b > a))
        if not test:
            raise ValueError(f"context feature {self.name!r}: the train range leaves no test range")
        object.__setattr__(self, "test", test)

    # ------------------------------------------------------------------ sampling
    def sample(self, rng: np.random.Generator, distribution: Distribution) -> float | list[float]:
        """Draw a value (a list of ``size`` values for a per-entity feature)."""
        if distribution == "train" and not self.integer:
            # lo + (hi - lo) * next_double is what Generator.uniform computes, draw for draw (the
            # same stream, bit for bit), without its per-call argument handling: a reset draws
            # every feature of every env that ends.
            lo, width = float(self.train[0]), float(self.train[1]) - float(self.train[0])
            if self.size is None:
                return lo + width * rng.random()
            return [lo + width * u for u in rng.random(self.size).tolist()]
        n = 1 if self.size is None else self.size
        if distribution == "train":
            values = self._uniform(rng, self.train, n)
        else:
            values = self._sample_bands(rng, n)
        out = [int(v) if self.integer else float(v) for v in values]
        return out[0] if self.size is None else out

    def _uniform(self, rng: np.random.Generator, bounds: tuple[float, float], n: int) -> np.ndarray:
        lo, hi = bounds
        if self.integer:
            return rng.integers(int(lo), int(hi) + 1, size=n)
        return rng.uniform(lo, hi, size=n)

    def _sample_bands(self, rng: np.random.Generator, n: int) -> np.ndarray:
        # Band chosen in proportion to its length; the upper band is sampled from its
        # top down so that its open end (the train boundary) is never drawn.
        widths = np.array([(b - a + 1) if self.integer else (b - a) for a, b in self.test], float)
        which = rng.choice(len(self.test), size=n, p=widths / widths.sum())
        out = np.empty(n)
        for k, (a, b) in enumerate(self.test):
            sel = which == k
            if self.integer:
                out[sel] = rng.integers(int(a), int(b) + 1, size=int(sel.sum()))
            elif k == 0 and a == self.low and b == self.train[0]:
                out[sel] = rng.uniform(a, b, size=int(sel.sum()))
            else:
                out[sel] = b - rng.uniform(0.0, b - a, size=int(sel.sum()))
        return out

    def in_train(self, value: float) -> bool:
        """Whether a scalar value lies in the train range."""
        return self.train[0] <= value <= self.train[1]

    # ---------------------------------------------------------------- validation
    def validate(self, value: Any) -> float | list[float]:
        """Check a user-given value and return it in canonical (JSON) form.

        A scalar feature takes a real number (a 0-d numeric array too); a per-entity feature a
        flat list, tuple or 1-D array of ``size`` of them. Strings, bools, complex numbers and
        nested lists are refused, never converted or flattened.
        """
        if self.size is None:
            if isinstance(value, np.ndarray) and value.ndim == 0:
                value = value[()]
            if isinstance(value, (list, tuple, np.ndarray)):
                raise ValueError(f"context feature {self.name!r} is a scalar, got {shown(value)}")
            return self._check_scalar(value)
        if isinstance(value, np.ndarray) and value.ndim == 1:
            entries = list(value)
        elif isinstance(value, (list, tuple)):
            entries = list(value)
        else:
            entries = None
        if entries is None or len(entries) != self.size:
            raise ValueError(
                f"context feature {self.name!r} takes a flat list of {self.size} values (one per entity), "
                f"got {shown(value)}"
            )
        return [self._check_scalar(v) for v in entries]

    def _check_scalar(self, value: Any) -> float:
        if isinstance(value, np.ndarray) and value.ndim == 0:
            value = value[()]
        if not is_real(value):
            raise ValueError(f"context feature {self.name!r} must be a number, got {shown(value)}")
        v = float(value)
        if not np.isfinite(v) or not self.low <= v <= self.high:
            raise ValueError(
                f"context feature {self.name!r} = {value!r} is out of range: "
                f"expected a value in [{self.low}, {self.high}]{' ' + self.unit if self.unit else ''}"
            )
        if self.integer:
            if v != int(v):
                raise ValueError(f"context feature {self.name!r} takes integers, got {value!r}")
            return int(v)
        return v

    def default_value(self) -> float | list[float]:
        """The default, broadcast to ``size`` entries for per-entity features."""
        d = int(self.default) if self.integer else float(self.default)
        return d if self.size is None else [d] * self.size

    @property
    def obs_size(self) -> int:
        """Entries this feature adds to an agent's observation when shown."""
        return 1 if self.size is None or self.per_agent else self.size


def context_space(features: Sequence[ContextFeature]) -> spaces.Dict:
    """The Gymnasium space of a task's contexts (bounds, not distributions)."""
    out = {}
    for f in features:
        shape = () if f.size is None else (f.size,)
        out[f.name] = spaces.Box(np.float32(f.low), np.float32(f.high), shape=shape, dtype=np.float32)
    return spaces.Dict(out)


_CANONICAL_JSON = json.JSONEncoder(sort_keys=True, separators=(",", ":"))  # json.dumps's, built once


def context_hash(values: Mapping[str, Any]) -> str:
    """A short stable id for a context's values."""
    blob = _CANONICAL_JSON.encode(values).encode()
    return hashlib.sha1(blob).hexdigest()[:10]


Selector = str | Callable[[np.random.Generator, list[Any], int], Any]


class ContextSampler:
    """Chooses each episode's context: CARL-style explicit sets, or a distribution.

    :param features: the task's declared features.
    :param distribution: ``"train"`` or ``"test"``; fills every feature a context leaves out.
    :param contexts: optional ``{id: partial_context}``; persists across resets.
    :param context_selector: ``"round_robin"``, ``"random"``, ``"static"`` (always the
        first id), or a callable ``(rng, ids, episode_index) -> id``.
    :param joint_sampler: optional ``(rng, distribution, partial) -> dict | None`` that draws
        the features ``partial`` lacks jointly (a task's ``sample_context``).
    """

    def __init__(
        self,
        features: Sequence[ContextFeature],
        distribution: str = "train",
        contexts: Mapping[Any, Mapping[str, Any]] | None = None,
        context_selector: Selector = "round_robin",
        joint_sampler: Callable[[np.random.Generator, str, dict[str, Any]], dict[str, Any] | None] | None = None,
    ) -> None:
        check_choice("context_distribution", distribution, DISTRIBUTIONS)
        named = isinstance(context_selector, str) and context_selector in SELECTORS
        if not named and not callable(context_selector):
            raise ValueError(f"context_selector={shown(context_selector)}: expected one of {SELECTORS} or a callable")
        self.features = {f.name: f for f in features}
        self.distribution = distribution
        self.selector = context_selector
        self.contexts: dict[Any, dict[str, Any]] = {}
        if check_optional_mapping("contexts", contexts) is not None:
            if len(contexts) == 0:
                raise ValueError("contexts={} is empty: give at least one context or None")
            self.contexts = {cid: self.validate(c) for cid, c in contexts.items()}
        self.joint_sampler = joint_sampler
        self._episode = 0

    def validate(self, partial: Mapping[str, Any]) -> dict[str, Any]:
        """Check a partial context: known names, values in range."""
        if not isinstance(partial, Mapping):
            kind = type(partial).__name__
            raise TypeError(f"a context must be a dict of feature values, got {shown(partial)} ({kind})")
        out = {}
        for name, value in partial.items():
            if name not in self.features:
                raise ValueError(f"unknown context feature {name!r}: this task has {sorted(self.features)}")
            out[name] = self.features[name].validate(value)
        return out

    def next(self, rng: np.random.Generator, pinned: Mapping[str, Any] | None = None) -> tuple[dict[str, Any], str]:
        """The next episode's full context values and its id."""
        base: dict[str, Any] = {}
        cid: str | None = None
        if self.contexts:
            ids = list(self.contexts)
            key = self._select(rng, ids)
            base = dict(self.contexts[key])
            cid = str(key)
        self._episode += 1
        if pinned is not None:
            base.update(self.validate(pinned))
        joint = None
        if self.joint_sampler is not None and any(name not in base for name in self.features):
            joint = self.joint_sampler(rng, self.distribution, dict(base))
        if joint:
            base.update({k: self.features[k].validate(v) for k, v in joint.items() if k not in base})
        values = {
            name: base[name] if name in base else f.sample(rng, self.distribution) for name, f in self.features.items()
        }
        if pinned is not None:
            cid = f"pinned/{context_hash(values)}"
        elif cid is None:
            cid = f"{self.distribution}/{context_hash(values)}"
        return values, cid

    def _select(self, rng: np.random.Generator, ids: list[Any]) -> Any:
        if callable(self.selector):
            key = self.selector(rng, ids, self._episode)
            try:
                known = key in self.contexts
            except TypeError:  # unhashable: a list, a dict, an array
                known = False
            if not known:
                raise ValueError(
                    f"context_selector returned {shown(key)} ({type(key).__name__}): expected one of the ids {ids}"
                )
            return key
        if self.selector == "random":
            return ids[int(rng.integers(len(ids)))]
        if self.selector == "static":
            return ids[0]
        return ids[self._episode % len(ids)]
