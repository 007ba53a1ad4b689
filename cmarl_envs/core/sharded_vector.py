"""B batched episodes sharded over worker processes, exchanged through shared memory.

:class:`ShardedVectorEnv` is what ``gymnasium.make_vec(id, num_envs=B, num_workers=W)``
returns for ``W >= 2``: the B episodes are split into W contiguous slices (the first
``B % W`` slices one env longer), and worker ``k`` runs a
:class:`~cmarl_envs.core.vector.BatchedJointVectorEnv` of its slice in its own process, so
the physics of the slices can run on W cores at once (where the machine has them free).

**What travels how.** One block of shared memory (:mod:`multiprocessing.shared_memory`),
allocated by the parent, holds the actions, the observations (``obs``, ``state``,
``action_mask``), rewards, terminations, truncations, each env's done flag and the array
infos (``individual_reward``, ``masked_action_replaced``); each worker reads and writes
its own rows. A step sends each worker a tuple of a few bytes over a pipe and gets back
``None``, or, on steps where episodes ended or restarted, the small Python values of
those episodes (their statistics, contexts and new ``context_id``); no array is pickled
per step. ``render()`` returns the workers' frames through the pipes (on demand only).

**Same semantics as one process.** The spaces, ``NEXT_STEP`` autoreset, infos (merged in
env order: ``cmarl_episode`` with ``_cmarl_episode``, ``context`` with ``_context``,
``context_id``) and error messages are those of ``BatchedJointVectorEnv`` with the same
B. Env ``i`` gets seed ``seed + i`` as there, so ``reset(seed=s)`` gives the same
trajectories for any W. Bad actions and bad reset arguments are rejected in the parent
before any worker moves, so a refused call leaves every shard as it was.

**Processes.** Workers start with ``"forkserver"`` by default (``"spawn"`` where the
platform has no forkserver): forking a parent that has started torch or other threads
can deadlock the child. They take about a second to start (each imports the package and
re-imports the main module, so scripts need the ``if __name__ == "__main__":`` guard);
``start_method="fork"`` starts in about 0.1 s where no threads run yet. ``close()``
(also run at garbage collection and interpreter exit) stops and joins the workers and
frees the shared memory. A worker that dies makes
the next call raise :class:`RuntimeError` naming it, and closes the env; no call waits
on a dead worker. A call interrupted (``KeyboardInterrupt``) while the workers run it
leaves their envs moved: the next ``step()`` raises and asks for a ``reset()``.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import sys
import traceback
import weakref
from collections.abc import Sequence
from multiprocessing import resource_tracker
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from multiprocessing.shared_memory import SharedMemory
from types import SimpleNamespace
from typing import Any, NoReturn

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from cmarl_envs.core.checks import check_int, is_integer, shown
from cmarl_envs.core.engine import EPISODE_KEY, ContextualBatch
from cmarl_envs.core.memory import check_fits
from cmarl_envs.core.task import BatchedTask
from cmarl_envs.core.vector import BatchedJointVectorEnv, check_usable, reset_arguments, step_actions

#: seconds ``close()`` waits for a worker to exit by itself before terminating it.
JOIN_TIMEOUT = 5.0
#: bytes per continuous action element reserved in shared memory (``np.longdouble`` fits).
_ACTION_ITEMSIZE = 16
_ALIGN = 64


def shard_bounds(num_envs: int, num_workers: int) -> list[tuple[int, int]]:
    """The ``[lo, hi)`` env range of each worker: contiguous, sizes differing by at most one."""
    base, extra = divmod(num_envs, num_workers)
    bounds, lo = [], 0
    for k in range(num_workers):
        hi = lo + base + (k < extra)
        bounds.append((lo, hi))
        lo = hi
    return bounds


class _Layout:
    """Where each shared array lives in the one shared-memory block: ``name -> (offset, shape, dtype)``."""

    def __init__(self, arrays: dict[str, tuple[tuple[int, ...], np.dtype]]) -> None:
        self.entries: dict[str, tuple[int, tuple[int, ...], str]] = {}
        offset = 0
        for name, (shape, dtype) in arrays.items():
            self.entries[name] = (offset, shape, np.dtype(dtype).str)
            nbytes = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
            offset += -(-max(nbytes, 1) // _ALIGN) * _ALIGN  # aligned starts keep numpy's vector loops fast
        self.nbytes = max(offset, 1)

    def views(self, buf: memoryview) -> dict[str, NDArray[Any]]:
        return {
            name: np.ndarray(shape, dtype=np.dtype(dtype), buffer=buf, offset=offset)
            for name, (offset, shape, dtype) in self.entries.items()
        }


def _attach_untracked(name: str) -> SharedMemory:
    """Open the parent's block without registering it with this process's resource tracker.

    Before Python 3.13 every ``SharedMemory`` opened is registered for unlinking, so a
    worker exiting would unlink (and warn about) the parent's block; the parent owns it.
    """
    if sys.version_info >= (3, 13):
        return SharedMemory(name=name, track=False)
    register = resource_tracker.register
    resource_tracker.register = lambda *args, **kwargs: None  # only this (single-threaded) worker's process
    try:
        return SharedMemory(name=name)
    finally:
        resource_tracker.register = register


def _worker(
    conn: Connection,
    task_class: type[BatchedTask],
    lo: int,
    hi: int,
    render_mode: str | None,
    kwargs: dict[str, Any],
    shm_name: str,
    layout: _Layout,
) -> None:
    """Run envs ``[lo, hi)`` as a ``BatchedJointVectorEnv``, serving the parent's commands."""
    # Ctrl-C goes to the whole process group; the parent handles it and closes us in order.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    shm = env = None
    try:
        shm = _attach_untracked(shm_name)
        full = layout.views(shm.buf)
        rows = {name: view[lo:hi] for name, view in full.items()}
        rows["actions"] = full["actions"]  # the whole block: continuous actions are raw bytes (see _actions)
        env = BatchedJointVectorEnv(task_class, num_envs=hi - lo, render_mode=render_mode, **kwargs)
        conn.send(("ok", None))
        while True:
            try:
                command, payload = conn.recv()
            except EOFError:  # the parent is gone
                return
            try:
                if command == "step":
                    reply = _worker_step(env, rows, payload, lo)
                elif command == "reset":
                    reply = _worker_reset(env, rows, *payload)
                elif command == "render":
                    reply = env.render()
                elif command == "close":
                    env.close()
                    env = None
                    conn.send(("ok", None))
                    return
                else:
                    raise RuntimeError(f"unknown command {command!r}")
            except Exception as exc:  # the parent re-raises it
                _send_error(conn, exc)
            else:
                conn.send(("ok", reply))
    except Exception as exc:  # construction failed: report it, then exit
        _send_error(conn, exc)
    finally:
        if env is not None:
            env.close()
        if shm is not None:
            rows = full = None  # views into the block must go before it can close
            try:
                shm.close()
            except BufferError:  # a view is still referenced somewhere: it unmaps when this process exits
                pass


def _send_error(conn: Connection, exc: BaseException) -> None:
    text = traceback.format_exc()
    try:
        conn.send(("error", (exc, text)))
    except Exception:  # an exception that does not pickle: keep its type name and message
        conn.send(("error", (RuntimeError(f"{type(exc).__name__}: {exc}"), text)))


def _write_observation(rows: dict[str, NDArray[Any]], obs: dict[str, NDArray[Any]]) -> None:
    for key, value in obs.items():
        rows[key][...] = value


def _worker_reset(
    env: BatchedJointVectorEnv, rows: dict[str, NDArray[Any]], seeds: list[int | None], options: dict[str, Any]
) -> dict[str, Any]:
    obs, info = env.reset(seed=seeds, options=options)
    _write_observation(rows, obs)
    rows["done"][...] = env.engine.done
    ids = np.flatnonzero(options["reset_mask"])
    return {"contexts": [info["context"][b] for b in ids], "context_ids": list(env.engine.context_ids)}


def _worker_step(env: BatchedJointVectorEnv, rows: dict[str, NDArray[Any]], dtype: str | None, lo: int) -> Any:
    actions = _actions(rows["actions"], dtype, env, lo)
    restart = np.flatnonzero(env._autoreset)  # the envs this step resets (NEXT_STEP), read before it clears
    obs, reward, terminated, truncated, info = env.step(actions.copy())
    _write_observation(rows, obs)
    rows["reward"][...] = reward
    rows["terminated"][...] = terminated
    rows["truncated"][...] = truncated
    rows["done"][...] = env.engine.done
    rows["individual_reward"][...] = info["individual_reward"]
    if "masked_action_replaced" in rows:
        rows["masked_action_replaced"][...] = info["masked_action_replaced"]
    ended = np.flatnonzero(terminated | truncated)
    if not ended.size and not restart.size:
        return None  # the usual step: everything is in shared memory
    reply: dict[str, Any] = {}
    if ended.size:
        reply["ended"] = ended
        reply["stats"] = {key: col[ended] for key, col in info[EPISODE_KEY].items()}
        reply["contexts"] = [info["context"][b] for b in ended]
    if restart.size:
        reply["restart"] = restart
        reply["context_ids"] = [env.engine.context_ids[b] for b in restart]
    return reply


def _actions(full: NDArray[Any], dtype: str | None, env: BatchedJointVectorEnv, lo: int) -> NDArray[Any]:
    """This worker's rows of the parent's actions: ``[B, n]`` int64, or continuous ones in the
    dtype the caller gave them (the block holds them as raw bytes, so that a float32 action
    reaches the task as float32, exactly as in one process)."""
    if dtype is None:
        return full[lo : lo + env.num_envs]
    per_env = int(np.prod(env.single_action_space.shape))
    total = full.size // (per_env * _ACTION_ITEMSIZE)
    flat = full[: total * per_env * np.dtype(dtype).itemsize].view(dtype)
    return flat.reshape(total, *env.single_action_space.shape)[lo : lo + env.num_envs]


def _shutdown(
    processes: list[BaseProcess], conns: list[Connection], shm: SharedMemory, views: list[dict[str, Any]]
) -> None:
    """Stop and join the workers, then free the shared memory (idempotent; the finalizer of the env)."""
    for conn, proc in zip(conns, processes):
        if proc.is_alive():
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
    for conn, proc in zip(conns, processes):
        try:  # read what is left (a pending reply, then the close acknowledgement) until the worker exits
            while proc.is_alive() and conn.poll(JOIN_TIMEOUT):
                conn.recv()
        except (EOFError, OSError):
            pass
        proc.join(JOIN_TIMEOUT)
        if proc.is_alive():
            proc.terminate()
            proc.join(JOIN_TIMEOUT)
        if proc.is_alive():
            proc.kill()
            proc.join()
        conn.close()
    conns.clear()
    views.clear()  # numpy views must go before the block can close
    try:
        shm.unlink()  # the name goes now; the memory as soon as nothing maps it
    except FileNotFoundError:
        pass
    try:
        shm.close()
    except BufferError:  # at garbage collection the env's own views may still exist: they unmap with it
        pass


class ShardedVectorEnv(VectorEnv):
    """B episodes of one task over W worker processes, as one Gymnasium ``VectorEnv``.

    :param task_class: the batched task.
    :param num_envs: B.
    :param num_workers: W, from 2 to B: each worker steps a slice of about B / W envs.
    :param render_mode: ``None`` or ``"rgb_array"`` (``render()`` returns B frames, in env order).
    :param start_method: the :mod:`multiprocessing` start method of the workers; default
        ``"forkserver"`` (``"spawn"`` where there is none).
    :param kwargs: the arguments of :class:`~cmarl_envs.core.vector.BatchedJointVectorEnv`
        (env and task arguments), given to every worker.

    Observations, rewards, flags and infos are those of ``BatchedJointVectorEnv(task_class,
    num_envs=B, ...)`` (see its docstring), seeds included: env ``i`` gets ``seed + i``.
    ``bounds[k]`` is the ``(lo, hi)`` env range of worker ``k``, ``processes`` the workers.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"]}

    def __init__(
        self,
        task_class: type[BatchedTask],
        num_envs: int,
        num_workers: int,
        render_mode: str | None = None,
        *,
        start_method: str | None = None,
        **kwargs: Any,
    ) -> None:
        num_envs = check_int("num_envs", num_envs, low=1)
        if not is_integer(num_workers):
            raise TypeError(
                f"num_workers must be None or an integer in [1, num_envs={num_envs}], "
                f"got {shown(num_workers)} ({type(num_workers).__name__})"
            )
        num_workers = int(num_workers)
        if num_workers == 1:
            raise ValueError(
                "num_workers=1: ShardedVectorEnv needs at least 2 workers; "
                "make_vec(..., num_workers=1) or BatchedJointVectorEnv runs every env in this process"
            )
        if not 1 <= num_workers <= num_envs:
            raise ValueError(
                f"num_workers={num_workers}: expected an integer in [1, num_envs={num_envs}] "
                "(each worker steps at least one env; 1 or None runs them all in this process)"
            )
        methods = mp.get_all_start_methods()
        if start_method is None:
            start_method = "forkserver" if "forkserver" in methods else "spawn"
        elif start_method not in methods:
            raise ValueError(f"start_method={start_method!r}: expected one of {methods} on this platform")
        # A one-env copy in this process: it checks every argument with the usual messages
        # before any worker starts, gives the spaces, and checks pinned contexts at reset.
        self._probe = BatchedJointVectorEnv(task_class, num_envs=1, render_mode=render_mode, **kwargs)
        probe = self._probe
        # All B envs, over all workers, on this machine (the one-env probe checked only itself),
        # before the batched spaces and the shared block, which are of B's size.
        per_env = max(probe.engine.bytes_per_env, probe.task.bytes_per_env)
        try:
            check_fits(num_envs, per_env, f"{probe.task.n_agents} agents of {probe.task.obs_dim} observations")
        except ValueError:
            probe.close()
            raise
        self.num_envs, self.num_workers, self.render_mode = num_envs, num_workers, render_mode
        self.single_observation_space = probe.single_observation_space
        self.single_action_space = probe.single_action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.metadata = dict(probe.metadata)
        self.bounds = shard_bounds(num_envs, num_workers)
        self._continuous = probe.task.continuous_shape is not None
        self._noop = probe.engine.masked_actions == "noop"
        # The observation dict's key order is BatchedJointVectorEnv's (spaces.Dict sorts its keys).
        self._obs_keys = [key for key in ("obs", "state", "action_mask") if key in self.single_observation_space.spaces]

        arrays = self._array_specs()
        self._layout = _Layout(arrays)
        self._shm = SharedMemory(create=True, size=self._layout.nbytes)
        self._views: list[dict[str, NDArray[Any]]] = [self._layout.views(self._shm.buf)]
        self._processes: list[BaseProcess] = []
        self._conns: list[Connection] = []
        self._unread: list[int] = []  # workers whose reply an interrupted call never read
        # From here on the finalizer frees whatever exists, even if a worker fails to start.
        self._finalizer = weakref.finalize(self, _shutdown, self._processes, self._conns, self._shm, self._views)
        ctx = mp.get_context(start_method)
        for lo, hi in self.bounds:
            parent_end, child_end = ctx.Pipe()
            proc = ctx.Process(
                target=_worker,
                args=(child_end, task_class, lo, hi, render_mode, kwargs, self._shm.name, self._layout),
                name=f"cmarl-shard-{lo}-{hi}",
                daemon=True,
            )
            proc.start()
            child_end.close()  # only the worker holds it now: its death reads as EOF here
            self._processes.append(proc)
            self._conns.append(parent_end)
        try:
            self._gather()
        except BaseException:
            self._finalizer()
            probe.close()
            raise
        self._checker: SimpleNamespace | None = self._action_checker(probe.engine)
        self._context_ids: list[str] = [""] * num_envs
        self._ever_reset = np.zeros(num_envs, bool)
        self._started = False

    # ------------------------------------------------------------------ set-up
    def _array_specs(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        B, probe = self.num_envs, self._probe
        n = probe.task.n_agents
        specs: dict[str, tuple[tuple[int, ...], np.dtype]] = {
            key: ((B, *space.shape), np.dtype(space.dtype)) for key, space in self.single_observation_space.items()
        }
        if self._continuous:
            shape = (B, *self.single_action_space.shape)
            specs["actions"] = ((int(np.prod(shape)) * _ACTION_ITEMSIZE,), np.dtype(np.uint8))
        else:
            specs["actions"] = ((B, n), np.dtype(np.int64))
        specs["reward"] = ((B,), np.dtype(np.float64))
        specs["terminated"] = ((B,), np.dtype(bool))
        specs["truncated"] = ((B,), np.dtype(bool))
        specs["done"] = ((B,), np.dtype(bool))
        specs["individual_reward"] = ((B, n), np.dtype(np.float64))
        if self._noop:
            specs["masked_action_replaced"] = ((B, n), np.dtype(np.int64))
        return specs

    def _action_checker(self, engine: ContextualBatch) -> SimpleNamespace:
        """An object that ``ContextualBatch.check_actions`` runs on, with the B envs' masks and done flags.

        The parent checks the actions of all B envs at once, with the engine's own code and
        messages (``env 7, agent_0: ...`` counts from 0 over all B), so that no worker steps
        when another would refuse.
        """
        B, n = self.num_envs, engine.n_agents
        view = self._views[0]
        checker = SimpleNamespace(
            task=SimpleNamespace(continuous_shape=engine.task.continuous_shape),
            num_envs=B,
            n_agents=n,
            n_actions=engine.n_actions,
            agent_names=engine.agent_names,
            masked_actions=engine.masked_actions,
            _has_mask=engine._has_mask,
            _rows=np.arange(B)[:, None],
            _agent_cols=np.arange(n)[None, :],
            done=view["done"],
            replaced=np.zeros((B, n), np.int64),
            replaced_total=np.zeros(B, np.int64),
        )
        masks = view.get("action_mask")
        checker.action_masks = lambda: masks
        checker.check_actions = ContextualBatch.check_actions.__get__(checker)
        checker._where = ContextualBatch._where.__get__(checker)
        return checker

    # ------------------------------------------------------------------ messages
    def _gather(self) -> list[Any]:
        """Each worker's reply, in order; re-raise a worker's exception; a dead worker closes the env."""
        replies, error = [], None
        for k, (conn, proc) in enumerate(zip(self._conns, self._processes)):
            try:
                if not conn.poll():
                    wait([conn, proc.sentinel])  # returns on a reply or on the worker's exit, never hangs on a dead one
                status, payload = conn.recv()
            except (EOFError, OSError):
                self._worker_died(k)
            except BaseException:  # KeyboardInterrupt: workers k.. still owe a reply (they ignore SIGINT)
                self._unread = list(range(k, len(self._conns)))
                raise
            if status == "error" and error is None:
                error = payload
            replies.append(payload)
        if error is not None:
            exc, text = error
            if sys.version_info >= (3, 11):
                exc.add_note(f"raised in a worker process:\n{text}")
            raise exc
        return replies

    def _broadcast(self, messages: Sequence[Any]) -> list[Any]:
        if self._unread:
            self._drain()
            if messages[0][0] != "reset":
                raise RuntimeError(
                    "a previous call was interrupted while the workers ran it, so their envs may have moved: "
                    "call reset() to go on"
                )
        for k, (conn, message) in enumerate(zip(self._conns, messages)):
            try:
                conn.send(message)
            except OSError:  # BrokenPipeError: the worker is gone
                self._worker_died(k)
        return self._gather()

    def _drain(self) -> None:
        """Read and drop the replies an interrupted call left in the pipes, so that replies match calls again."""
        for k in self._unread:
            conn, proc = self._conns[k], self._processes[k]
            try:
                if not conn.poll():
                    wait([conn, proc.sentinel])
                conn.recv()
            except (EOFError, OSError):
                self._worker_died(k)
        self._unread = []
        self._started = False  # until the reset that follows

    def _worker_died(self, k: int) -> NoReturn:
        """Close the env (the other workers stop, the memory is freed), then say which worker died."""
        proc = self._processes[k]
        proc.join(1.0)
        pid, code = proc.pid, proc.exitcode
        lo, hi = self.bounds[k]
        self.close()
        raise RuntimeError(
            f"worker {k} (pid {pid}, envs {lo}..{hi - 1}) died with exit code {code}; "
            "the vector env is closed: build a new one"
        )

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """Reset every env (or those in ``options["reset_mask"]``); env ``i`` gets ``seed + i``.

        The arguments are those of :meth:`BatchedJointVectorEnv.reset`, checked here in full
        before any worker resets.
        """
        check_usable(self.closed)
        mask, seeds, pinned = reset_arguments(seed, options, self.num_envs, self._ever_reset)
        ids = np.flatnonzero(mask)
        if ids.size:  # what ContextualBatch.reset checks before it touches an episode
            self._probe.engine.check_pinned(0, pinned)
        replies = self._broadcast(
            [("reset", (seeds[lo:hi], {"reset_mask": mask[lo:hi], "context": pinned})) for lo, hi in self.bounds]
        )
        contexts: list[Any] = []
        for (lo, hi), reply in zip(self.bounds, replies):
            contexts += reply["contexts"]
            self._context_ids[lo:hi] = reply["context_ids"]
        self._started = True
        self._ever_reset[ids] = True
        present = np.zeros(self.num_envs, bool)
        present[ids] = True
        context = np.full(self.num_envs, None, dtype=object)
        for b, value in zip(ids, contexts):
            context[b] = value
        info = {"context": context, "_context": present, "context_id": np.array(self._context_ids, dtype=object)}
        return self._observation(), info

    def step(
        self, actions: NDArray[Any]
    ) -> tuple[dict[str, NDArray[Any]], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """Step every env; envs that ended at the previous step are reset instead."""
        check_usable(self.closed, self._started)
        checker = self._checker
        # BatchedJointVectorEnv.step's checks, then the engine's, on all B envs at once.
        actions = step_actions(actions, self.num_envs, self._continuous, checker.n_actions, checker._where)
        checker.check_actions(actions)
        view = self._views[0]
        if self._continuous:
            raw = view["actions"].reshape(-1)[: actions.nbytes].view(actions.dtype)
            raw[...] = actions.reshape(-1)
            message = ("step", actions.dtype.str)
        else:
            view["actions"][...] = actions
            message = ("step", None)
        replies = self._broadcast([message] * self.num_workers)
        reward, terminated, truncated = view["reward"].copy(), view["terminated"].copy(), view["truncated"].copy()
        info: dict[str, Any] = {"individual_reward": view["individual_reward"].copy()}
        if self._noop:
            info["masked_action_replaced"] = view["masked_action_replaced"].copy()
        if any(reply is not None and "ended" in reply for reply in replies):
            info.update(self._episode_infos(replies))
        for (lo, _), reply in zip(self.bounds, replies):
            if reply is not None and "restart" in reply:
                for b, cid in zip(reply["restart"], reply["context_ids"]):
                    self._context_ids[lo + b] = cid
        info["context_id"] = np.array(self._context_ids, dtype=object)
        return self._observation(), reward, terminated, truncated, info

    def _episode_infos(self, replies: list[Any]) -> dict[str, Any]:
        """``cmarl_episode``, ``context`` and their flags, from the shards' ended episodes, in env order."""
        B = self.num_envs
        stats: dict[str, NDArray[Any]] = {}
        context = np.full(B, None, dtype=object)
        flags = np.zeros(B, bool)
        for (lo, _), reply in zip(self.bounds, replies):
            if reply is None or "ended" not in reply:
                continue
            ids = lo + reply["ended"]
            flags[ids] = True
            for key, values in reply["stats"].items():
                if key not in stats:  # dtype of the first ended env, as in one process
                    stats[key] = np.zeros(B, dtype=values.dtype)
                stats[key][ids] = values
            for b, value in zip(ids, reply["contexts"]):
                context[b] = value
        return {EPISODE_KEY: stats, "_" + EPISODE_KEY: flags, "context": context, "_context": flags.copy()}

    def _observation(self) -> dict[str, NDArray[Any]]:
        view = self._views[0]
        return {key: view[key].copy() for key in self._obs_keys}

    def render(self) -> tuple[NDArray[np.uint8], ...] | None:
        """One frame per env when ``render_mode="rgb_array"``, in env order."""
        check_usable(self.closed)
        if self.render_mode is None:
            return None
        frames: list[NDArray[np.uint8]] = []
        for part in self._broadcast([("render", None)] * self.num_workers):
            frames += part
        return tuple(frames)

    @property
    def processes(self) -> tuple[BaseProcess, ...]:
        """The worker processes, in env order (for monitoring; ``close()`` stops them)."""
        return tuple(self._processes)

    @property
    def shared_memory_name(self) -> str:
        """The name of the shared-memory block (freed by ``close()``)."""
        return self._shm.name

    def close_extras(self, **kwargs: Any) -> None:
        """Stop and join the workers, free the shared memory, release the one-env copy."""
        self._checker = None  # it holds views into the block
        self._finalizer()
        self._probe.close()
