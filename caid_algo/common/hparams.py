"""The constructor's hyperparameters, checked in one place (by the constructor, and so by ``load``)."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

from caid_algo.common.checks import (
    check_int,
    check_keys,
    check_optional_bool,
    check_optional_int,
    check_optional_path,
    check_real,
    check_seed,
)
from caid_algo.common.defaults import POLICY_KWARGS, TABLE2

_positive = partial(check_real, low=0, low_open=True)
_fraction = partial(check_real, low=0, high=1)
_count = partial(check_int, low=1)

#: the rule of each argument that several algorithms take (the loops', VMIX's and RIIT's), in checking order
RULES: dict[str, Callable[[str, Any], Any]] = {
    "learning_rate": _positive,
    "buffer_size": _count,
    "batch_size": _count,
    "gamma": _fraction,
    "td_lambda": _fraction,
    "exploration_initial_eps": _fraction,
    "exploration_final_eps": _fraction,
    "target_update_interval": _count,
    "max_grad_norm": _positive,
    "exploration_steps": partial(check_int, low=0),
    "train_every_episodes": partial(check_optional_int, low=1),
    "n_envs": _count,
    "obs_agent_id": check_optional_bool,
    "tensorboard_log": check_optional_path,
    "verbose": partial(check_int, low=0, high=2),
    "seed": check_seed,
}


def check_hparams(hp: dict[str, Any]) -> dict[str, Any]:
    """The arguments that :data:`RULES` names, as plain Python values (so that ``save`` can write them as JSON).

    :param hp: the constructor's arguments by name; those :data:`RULES` does not name are returned as
        they are, for the algorithm to check (its own arguments, ``policy_kwargs``, relations between them).
    :return: the same, ints as ``int``, numbers as ``float``, paths as ``str``.
    :raises TypeError: for a value of the wrong kind (a float step count, a string flag).
    :raises ValueError: for a value out of range (``batch_size=0``, ``exploration_initial_eps=5``, NaN).
    """
    out = dict(hp)
    for name, check in RULES.items():
        if name in hp:
            out[name] = check(name, hp[name])
    return out


def check_sizes(policy_kwargs: Any, allowed: dict[str, str]) -> dict[str, int] | None:
    """``policy_kwargs``: None, or network sizes with keys among ``allowed`` (name -> meaning), each >= 1.

    :raises TypeError, ValueError: naming the key, its value and what was expected.
    """
    if policy_kwargs is None:
        return None
    pk = check_keys("policy_kwargs", policy_kwargs, allowed)
    return {k: check_int(f"policy_kwargs[{k!r}]", v, low=1) for k, v in pk.items()}


def check_policy_kwargs(policy_kwargs: Any) -> dict[str, int] | None:
    """The value-decomposition loop's sizes (:data:`~caid_algo.common.defaults.POLICY_KWARGS`), each >= 1.

    CAID's ``caid_n_heads`` must divide its ``caid_d_model`` (each head gets ``d_model / n_heads`` dimensions).

    :raises TypeError, ValueError: naming the key, its value and what was expected.
    """
    out = check_sizes(policy_kwargs, POLICY_KWARGS)
    if out is None:
        return None
    d_model = out.get("caid_d_model", TABLE2.caid_d_model)
    heads = out.get("caid_n_heads", TABLE2.caid_n_heads)
    if d_model % heads:
        raise ValueError(
            f"policy_kwargs caid_d_model={d_model} must be a multiple of caid_n_heads={heads} (each head gets "
            "d_model / n_heads dimensions)"
        )
    return out
