"""Random-generator states as plain JSON data: taken for ``save``, checked and given back by ``load``.

Covered: torch's CPU generator (and CUDA's where present), numpy's global generator, Python's
``random``, any numpy ``Generator`` (by its bit generator's state) and every numpy generator an
env draws from (:func:`env_rng_states`). Arrays inside a state become lists; numbers stay exact
(JSON integers have no size limit). A state read back from a file is first tried on a scratch
generator of the same kind (:func:`check_states`), so that a bad file fails before any live
generator changes.
"""

from __future__ import annotations

import random
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import torch

#: the numpy bit generators a state may name (a file cannot make ``load`` call anything else).
BIT_GENERATORS: dict[str, type[np.random.BitGenerator]] = {
    cls.__name__: cls for cls in (np.random.PCG64, np.random.PCG64DXSM, np.random.MT19937, np.random.Philox,
                                  np.random.SFC64)
}  # fmt: skip


class RNGStateError(ValueError):
    """A saved generator state that does not fit its generator (raised by :func:`check_states`)."""


def to_json(value: Any) -> Any:
    """Arrays and tuples inside a state as lists, numpy scalars as Python numbers."""
    if isinstance(value, dict):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_json(v) for v in value]
    if isinstance(value, np.ndarray | torch.Tensor):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def bit_generator(state: Any, where: str) -> np.random.BitGenerator:
    """A fresh bit generator of the kind ``state`` names, given that state.

    :raises RNGStateError: if the kind is not in :data:`BIT_GENERATORS` or the state does not fit it.
    """
    kind = state.get("bit_generator") if isinstance(state, dict) else None
    if not isinstance(kind, str) or kind not in BIT_GENERATORS:  # a list here would be unhashable
        raise RNGStateError(f"{where}: expected a numpy bit-generator state naming one of {sorted(BIT_GENERATORS)}")
    gen = BIT_GENERATORS[kind]()
    try:
        gen.state = state
    except Exception as e:  # numpy's setters raise TypeError, ValueError, KeyError, OverflowError...
        raise RNGStateError(f"{where}: not a valid {kind} state ({type(e).__name__}: {e})") from None
    return gen


def global_states() -> dict[str, Any]:
    """torch (CPU and CUDA), numpy's global generator and Python's ``random``, as JSON data."""
    return {
        "torch": torch.get_rng_state().tolist(),
        "cuda": [s.tolist() for s in torch.cuda.get_rng_state_all()] if torch.cuda.is_available() else None,
        "numpy": to_json(np.random.get_state(legacy=False)),
        "python": to_json(random.getstate()),
    }


def _byte_tensor(value: Any, where: str) -> torch.Tensor:
    if not isinstance(value, list) or not all(type(b) is int and 0 <= b <= 255 for b in value):
        raise RNGStateError(f"{where}: expected a generator state as a list of bytes (integers 0-255)")
    return torch.tensor(value, dtype=torch.uint8)


def _torch_state(value: Any, where: str) -> torch.Tensor:
    state = _byte_tensor(value, where)
    try:
        torch.Generator().set_state(state)  # a scratch generator: the live one is left alone
    except RuntimeError as e:
        raise RNGStateError(f"{where}: not a state of torch's CPU generator ({e})") from None
    return state


def _python_state(value: Any, where: str) -> tuple[Any, ...]:
    try:
        version, internal, gauss = value
        state = (version, tuple(internal), gauss)
        random.Random().setstate(state)
    except Exception as e:  # TypeError, ValueError, OverflowError: any means the state is not one
        raise RNGStateError(f"{where}: expected Python random's state [version, [625 ints], gauss] ({e})") from None
    return state


def _numpy_state(value: Any, where: str) -> dict[str, Any]:
    try:
        np.random.RandomState().set_state(value)
    except Exception as e:  # TypeError, ValueError, KeyError, OverflowError: any means the state is not one
        raise RNGStateError(f"{where}: expected numpy's global MT19937 state ({type(e).__name__}: {e})") from None
    return value


def check_states(states: Any, where: str) -> dict[str, Any]:
    """Check the states of :func:`global_states` (plus ``model``, the exploration generator, and ``env``).

    :return: the states in the form the generators take.
    :raises RNGStateError: naming the first state that does not fit.
    """
    if not isinstance(states, dict):
        raise RNGStateError(f"{where}: expected an object of generator states")
    missing = {"torch", "cuda", "numpy", "python", "model", "env"} - set(states)
    if missing:
        raise RNGStateError(f"{where}: missing generator state(s) {sorted(missing)}")
    cuda = states["cuda"]
    if cuda is not None and not isinstance(cuda, list):
        raise RNGStateError(f"{where}.cuda: expected null or a list of device states")
    envs = states["env"]
    if not isinstance(envs, dict):
        raise RNGStateError(f"{where}.env: expected an object mapping env paths to bit-generator states")
    bit_generator(states["model"], f"{where}.model")
    for path, s in envs.items():
        bit_generator(s, f"{where}.env[{path!r}]")
    return {
        "torch": _torch_state(states["torch"], f"{where}.torch"),
        # CUDA states are only checked as bytes: a CPU-only machine has no CUDA generator to try them on
        "cuda": None if cuda is None else [_byte_tensor(s, f"{where}.cuda[{i}]") for i, s in enumerate(cuda)],
        "numpy": _numpy_state(states["numpy"], f"{where}.numpy"),
        "python": _python_state(states["python"], f"{where}.python"),
        "model": states["model"],
        "env": envs,
    }


def set_global_states(states: dict[str, Any]) -> None:
    """Give torch, numpy and Python's ``random`` the states that :func:`check_states` returned.

    CUDA's states are set where the machine has as many devices as were saved (first, since only they
    can still fail; call this inside :func:`global_states_kept_on_error`).

    :raises RNGStateError: if the CUDA states do not fit this machine's generators.
    """
    cuda = states["cuda"]
    if cuda is not None and torch.cuda.is_available() and len(cuda) == torch.cuda.device_count():
        try:
            torch.cuda.set_rng_state_all(cuda)
        except RuntimeError as e:
            raise RNGStateError(f"the saved CUDA generator states do not fit this machine's ({e})") from None
    torch.set_rng_state(states["torch"])
    np.random.set_state(states["numpy"])
    random.setstate(states["python"])


@contextmanager
def global_states_kept_on_error() -> Iterator[None]:
    """Put torch's, numpy's and Python's global generators back as they were if the block raises.

    ``load`` builds a model (whose seed reseeds them) before it knows that the rest of the
    file is sound; a failed load must leave the caller's generators untouched.
    """
    saved = (torch.get_rng_state(), np.random.get_state(), random.getstate())
    cuda = torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None
    try:
        yield
    except BaseException:
        torch.set_rng_state(saved[0])
        np.random.set_state(saved[1])
        random.setstate(saved[2])
        if cuda is not None:
            torch.cuda.set_rng_state_all(cuda)
        raise


# ---------------------------------------------------------------------- the env's generators
def _rng_slots(venv: Any) -> list[tuple[str, Any, str, int | None]]:
    """Where the numpy generators an env draws from live: ``(path, owner, attribute, list index)``.

    Follows ``envs`` (a ``SyncVectorEnv``), ``env`` (wrappers, ``JointAgentEnv``) and
    ``engine`` (the cmarl core, whose ``rngs`` hold one generator per batched env), and takes
    ``np_random`` / ``_np_random`` / ``rng`` / ``rngs`` from each object's own attributes (a
    gymnasium ``np_random`` property is not triggered; an unset ``_np_random`` is a slot too).
    """
    slots: list[tuple[str, Any, str, int | None]] = []
    seen: set[int] = set()

    def visit(obj: Any, path: str) -> None:
        if id(obj) in seen or not hasattr(obj, "__dict__"):
            return
        seen.add(id(obj))
        attrs = vars(obj)
        for name in ("np_random", "_np_random", "rng", "rngs"):
            value = attrs.get(name, False)
            if isinstance(value, list):
                slots.extend((f"{path}.{name}[{i}]", obj, name, i) for i, v in enumerate(value)
                             if isinstance(v, np.random.Generator))  # fmt: skip
            elif isinstance(value, np.random.Generator) or (value is None and name.endswith("np_random")):
                slots.append((f"{path}.{name}", obj, name, None))
        for name in ("envs", "env", "engine", "vector_env"):
            child = attrs.get(name)
            for i, c in enumerate(child) if isinstance(child, list | tuple) else [(None, child)]:
                if c is not None:
                    visit(c, f"{path}.{name}" + ("" if i is None else f"[{i}]"))

    visit(venv, "env")
    return slots


def env_rng_states(venv: Any) -> dict[str, dict[str, Any]]:
    """The bit-generator states (JSON data) of every generator of :func:`_rng_slots` that is set."""
    out = {}
    for path, owner, name, i in _rng_slots(venv):
        g = getattr(owner, name) if i is None else getattr(owner, name)[i]
        if isinstance(g, np.random.Generator):
            out[path] = to_json(g.bit_generator.state)
    return out


def set_env_rng_states(venv: Any, states: dict[str, dict[str, Any]]) -> None:
    """Give the env's generators the states :func:`env_rng_states` took (unset ones are created).

    Each state is checked on a fresh bit generator first (:func:`bit_generator`).
    """
    for path, owner, name, i in _rng_slots(venv):
        if path not in states:
            continue
        fresh = np.random.Generator(bit_generator(states[path], f"env generator {path}"))
        g = getattr(owner, name) if i is None else getattr(owner, name)[i]
        if isinstance(g, np.random.Generator) and type(g.bit_generator) is type(fresh.bit_generator):
            g.bit_generator.state = fresh.bit_generator.state
        elif i is None:
            setattr(owner, name, fresh)
        else:
            getattr(owner, name)[i] = fresh
