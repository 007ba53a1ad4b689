"""The constructor's hyperparameters, checked in one place (by the constructor, and so by ``load``)."""

from __future__ import annotations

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


def check_policy_kwargs(policy_kwargs: Any) -> dict[str, int]:
    """Known keys (:data:`~caid_algo.common.defaults.POLICY_KWARGS`), each a width or count >= 1.

    :raises TypeError, ValueError: naming the key, its value and what was expected.
    """
    if policy_kwargs is None:
        return {}
    pk = check_keys("policy_kwargs", policy_kwargs, POLICY_KWARGS)
    out = {k: check_int(f"policy_kwargs[{k!r}]", v, low=1) for k, v in pk.items()}
    d_model = out.get("caid_d_model", TABLE2.caid_d_model)
    heads = out.get("caid_n_heads", TABLE2.caid_n_heads)
    if d_model % heads:
        raise ValueError(
            f"policy_kwargs caid_d_model={d_model} must be a multiple of caid_n_heads={heads} (each head gets "
            "d_model / n_heads dimensions)"
        )
    return out


def check_hparams(hp: dict[str, Any]) -> dict[str, Any]:
    """The base constructor's arguments, as plain Python values (so that ``save`` can write them as JSON).

    :param hp: the arguments by name (those of :class:`~caid_algo.common.off_policy.ValueDecomposition`).
    :return: the same, ints as ``int``, numbers as ``float``, paths as ``str``.
    :raises TypeError: for a value of the wrong kind (a float step count, a string flag).
    :raises ValueError: for a value out of range (``batch_size=0``, ``exploration_initial_eps=5``, NaN).
    """
    out = dict(hp)
    out["learning_rate"] = check_real("learning_rate", hp["learning_rate"], low=0, low_open=True)
    out["buffer_size"] = check_int("buffer_size", hp["buffer_size"], low=1)
    out["batch_size"] = check_int("batch_size", hp["batch_size"], low=1)
    if out["batch_size"] > out["buffer_size"]:
        raise ValueError(f"batch_size {out['batch_size']} exceeds buffer_size {out['buffer_size']}")
    for name in ("gamma", "td_lambda", "exploration_initial_eps", "exploration_final_eps"):
        out[name] = check_real(name, hp[name], low=0, high=1)
    out["target_update_interval"] = check_int("target_update_interval", hp["target_update_interval"], low=1)
    out["max_grad_norm"] = check_real("max_grad_norm", hp["max_grad_norm"], low=0, low_open=True)
    out["exploration_steps"] = check_int("exploration_steps", hp["exploration_steps"], low=0)
    out["train_every_episodes"] = check_optional_int("train_every_episodes", hp["train_every_episodes"], low=1)
    out["n_envs"] = check_int("n_envs", hp["n_envs"], low=1)
    out["obs_agent_id"] = check_optional_bool("obs_agent_id", hp["obs_agent_id"])
    out["policy_kwargs"] = check_policy_kwargs(hp["policy_kwargs"]) if hp["policy_kwargs"] is not None else None
    out["tensorboard_log"] = check_optional_path("tensorboard_log", hp["tensorboard_log"])
    out["verbose"] = check_int("verbose", hp["verbose"], low=0, high=2)
    out["seed"] = check_seed("seed", hp["seed"])
    return out
