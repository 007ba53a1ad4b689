"""What task a model was trained on, as JSON data: saved with the model and compared on ``load``.

A value-decomposition model fits any env with the same spaces, so the spaces alone let a
Balance model load onto Dispersion. :func:`describe_env` records the task (its Gymnasium id,
or the env's own ``metadata["name"]``) and its context settings (the cmarl engine's
``context_distribution``, ``contexts``, ``permute_agents``, shown features, ``max_cycles``, and
the Gymnasium spec's kwargs); :func:`task_differences` lists what differs between two records.
"""

from __future__ import annotations

import json
import re
from typing import Any

#: spec kwargs that are not context settings: how many copies run (``make_vec`` adds them), and the
#: task name of a cmarl id (the id itself is compared).
_NOT_TASK_KWARGS = ("num_envs", "vectorization_mode", "vector_kwargs", "wrappers", "name")


def _json_data(value: Any) -> Any:
    """``value`` as JSON data (what a JSON file gives back: string keys, lists); other objects by name."""

    def name(obj: Any) -> str:
        return getattr(obj, "__qualname__", None) or type(obj).__name__

    return json.loads(json.dumps(value, default=name))


def _walk(venv: Any) -> list[Any]:
    """The vector env, then the objects it wraps (``envs[0]``, ``env``, ``unwrapped``), outermost first."""
    out: list[Any] = []
    obj = venv
    while obj is not None and all(obj is not o for o in out) and len(out) < 32:
        out.append(obj)
        attrs = getattr(obj, "__dict__", {})
        envs = attrs.get("envs")
        obj = envs[0] if isinstance(envs, list | tuple) and envs else attrs.get("env")
    return out


def _cmarl_id(metadata_name: str) -> str | None:
    """The Gymnasium id of a cmarl task from its PettingZoo name (``balance_v0``), or None."""
    import cmarl_envs

    match = re.fullmatch(r"(.+)_v(\d+)", metadata_name)
    if match and match.group(1) in cmarl_envs.list_envs():
        return cmarl_envs.gym_id(match.group(1), int(match.group(2)))
    return None


def describe_env(venv: Any, source: Any = None) -> dict[str, Any]:
    """The task and context settings of a vector env of joint views.

    :param venv: the vector env collection runs on.
    :param source: what the user passed (a Gymnasium id names the task even where the env does not).
    :return: ``{"id", "name", "kwargs", "context"}``; each is None where the env does not say.
    """
    objs = _walk(venv)
    spec = next((o.spec for o in objs if getattr(o, "spec", None) is not None), None)
    names = [o.metadata["name"] for o in objs if isinstance(getattr(o, "metadata", None), dict) and
             isinstance(o.metadata.get("name"), str)]  # fmt: skip
    name = names[-1] if names else None  # the innermost env's own name
    env_id = spec.id if spec is not None else source if isinstance(source, str) else None
    if env_id is None and name is not None:
        env_id = _cmarl_id(name)
    kwargs = None
    if spec is not None:
        kwargs = {k: v for k, v in spec.kwargs.items() if k not in _NOT_TASK_KWARGS}
    engine = next((o.engine for o in objs if getattr(o, "engine", None) is not None), None)
    context = None
    if engine is not None:
        sampler = engine.samplers[0]
        context = {
            "context_distribution": engine.context_distribution,
            "contexts": sampler.contexts or None,
            "context_selector": sampler.selector if sampler.contexts else None,
            "permute_agents": engine.permute_agents,
            "obs_context_features": engine.shown_features,
            "max_cycles": engine.max_cycles,
        }
    return _json_data({"id": env_id, "name": name, "kwargs": kwargs, "context": context})


def task_differences(saved: Any, current: dict[str, Any]) -> tuple[list[str], list[str]]:
    """What differs between the saved description and the env's.

    :return: differences of task (another id, or another name where neither has an id) and
        differences of context settings or kwargs, each as ``"what: saved -> now"`` lines. Where
        one side does not say, nothing is compared.
    """
    if not isinstance(saved, dict):
        return [], []
    task: list[str] = []
    if saved.get("id") is not None and current.get("id") is not None:
        if saved["id"] != current["id"]:
            task.append(f"env id: {saved['id']!r} -> {current['id']!r}")
    elif saved.get("name") is not None and current.get("name") is not None and saved["name"] != current["name"]:
        task.append(f"env name: {saved['name']!r} -> {current['name']!r}")
    settings: list[str] = []
    compared: set[str] = set()
    for group in ("context", "kwargs"):  # the engine's settings first: a spec kwarg may repeat one of them
        old, new = saved.get(group), current.get(group)
        if not isinstance(old, dict) or not isinstance(new, dict):
            continue
        for key in sorted((set(old) | set(new)) - compared):
            if old.get(key) != new.get(key):
                settings.append(f"{key}: {old.get(key)!r} -> {new.get(key)!r}")
        compared |= set(old) | set(new)
    return task, settings
