"""Frames per second of random-policy TorchRL rollouts: our native env, VMAS's, and ours through PettingZooWrapper.

For each physics task and batch size B (a frame is one env-step of one of the B envs):

- ``native``: :class:`cmarl_envs.torchrl.NativeTorchRLEnv` of ``batch_size=[B]``,
  ``env.rollout(T, break_when_any_done=False)`` with TorchRL's random policy (the action
  spec's ``rand()``), resets of finished episodes included;
- ``vmas``: ``torchrl.envs.VmasEnv`` of the same scenario and kwargs as
  ``benchmarks/physics_throughput.py`` (BenchMARL's), ``num_envs=B``, categorical actions,
  ``max_steps`` = our task's ``max_cycles``, on the CPU with one torch thread;
- ``serial``: ``SerialEnv(B, PettingZooWrapper(cmarl_envs.make(task), use_mask=True))`` under
  TorchRL's ``ActionMask`` (a stacked spec carries no per-step masks), at ``--serial-batch``
  only (one Python step per env);
- the wrapper's own cost: ``env.step(td)`` of the native env against the
  :class:`~cmarl_envs.core.vector.BatchedJointVectorEnv` step underneath, both with the same
  pre-drawn actions, in ``--repeats`` interleaved rounds; ``overhead = 1 - t_vector / t_native``, the
  median over rounds (the issue's bar: below 20 % at B = 1,024).

``--traffic`` adds the traffic choice, random rollouts at B = 2 on ``traffic_grid3x4``: our env
over our ``ShardedVectorEnv`` (what :func:`cmarl_envs.torchrl.make_torchrl_env` builds) against
TorchRL's ``ParallelEnv`` of two one-episode native envs (under ``ActionMask``).

Each rate is the best of ``--repeats``. Results go to ``benchmarks/results/torchrl_throughput.json``
with the load average before and after each session (``--append`` adds a session's rows to the
file, so the measurement can be taken in parts); ``--markdown`` prints the table of ``docs/benchmarks.md``.

    python benchmarks/torchrl_throughput.py                        # B = 64, 1024, 4096, five tasks
    python benchmarks/torchrl_throughput.py --tasks balance --batch-sizes 64 --steps 10 --repeats 1   # a smoke run
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import sys
import time
from datetime import datetime, timezone
from functools import partial
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

_start = multiprocessing.get_start_method(allow_none=True)
from torchrl.envs import ActionMask, ParallelEnv, PettingZooWrapper, SerialEnv, TransformedEnv, VmasEnv  # noqa: E402

multiprocessing.set_start_method(_start, force=True)  # torchrl's import switched it to "spawn"

from physics_throughput import VMAS_SCENARIOS  # noqa: E402

import cmarl_envs  # noqa: E402
from cmarl_envs.core.registry import task_module  # noqa: E402
from cmarl_envs.torchrl import NativeTorchRLEnv, make_torchrl_env  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "torchrl_throughput.json"
TASKS = list(VMAS_SCENARIOS)
OVERHEAD_BAR = 0.20  # of the native step, at B = 1024


def best_rate(frames: int, run: Any, repeats: int) -> float:
    """``frames`` per second of ``run()``, the best of ``repeats``."""
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        best = max(best, frames / (time.perf_counter() - start))
    return best


def rollout_rate(env: Any, batch: int, steps: int, repeats: int) -> float:
    """Frames/s of ``env.rollout(steps)`` with TorchRL's random policy, after a short warm-up."""
    env.rollout(3, break_when_any_done=False)
    return best_rate(batch * steps, lambda: env.rollout(steps, break_when_any_done=False), repeats)


def step_times(task: str, batch: int, steps: int, repeats: int) -> dict[str, float]:
    """Seconds per step of the native env's ``step`` and of the vector env under it, the same actions."""
    env = NativeTorchRLEnv(task, batch, seed=0)
    td = env.reset()
    pool = [env.full_action_spec["agents", "action"].rand() for _ in range(8)]
    vec = env.vector_env

    def native() -> None:
        for t in range(steps):
            td.pop("next", None)  # what a rollout passes in: the step's root keys, no previous "next" to merge
            td.set(("agents", "action"), pool[t % 8])
            env.step(td)

    arrays = [a.numpy() for a in pool]

    def vector() -> None:
        for t in range(steps):
            vec.step(arrays[t % 8])

    # Interleaved rounds, so that the load of the moment weighs on both alike: seconds per step, the best
    # round of each, and the overhead as the median over rounds of each round's own ratio (a best-of pair
    # taken from different rounds reads the machine's noise as a negative overhead).
    native()
    rounds = [(1.0 / best_rate(steps, native, 1), 1.0 / best_rate(steps, vector, 1)) for _ in range(repeats)]
    env.close()
    t_native, t_vector = min(n for n, _ in rounds), min(v for _, v in rounds)
    overhead = float(np.median([1.0 - v / n for n, v in rounds]))
    return {"native_step_s": t_native, "vector_step_s": t_vector, "overhead": overhead}


def vmas_env(task: str, batch: int) -> VmasEnv:
    scenario, kwargs = VMAS_SCENARIOS[task]
    max_steps = task_module(task).task_class.default_max_cycles
    return VmasEnv(
        scenario, num_envs=batch, continuous_actions=False, categorical_actions=True, device="cpu",
        max_steps=max_steps, seed=0, **kwargs,
    )  # fmt: skip


def serial_env(task: str, batch: int) -> TransformedEnv:
    base = SerialEnv(batch, lambda: PettingZooWrapper(cmarl_envs.make(task), use_mask=True))
    return TransformedEnv(base, ActionMask(("agent", "action"), ("agent", "action_mask")))


def measure_task(task: str, batches: list[int], args: argparse.Namespace, record: dict[str, Any]) -> None:
    """Measure ``task`` at each B, adding each row to ``record`` (and the results file) as it comes."""
    for batch in batches:
        if f"{task}:{batch}" in args.skip:
            continue
        row: dict[str, Any] = {"task": task, "batch": batch}
        env = NativeTorchRLEnv(task, batch, seed=0)
        row["native_fps"] = rollout_rate(env, batch, args.steps, args.repeats)
        env.close()
        row.update(step_times(task, batch, args.steps, args.repeats))
        if not args.no_vmas:
            venv = vmas_env(task, batch)
            row["vmas_fps"] = rollout_rate(venv, batch, args.steps, args.repeats)
            venv.close()
        if batch == args.serial_batch:
            senv = serial_env(task, batch)
            row["serial_pettingzoo_fps"] = rollout_rate(senv, batch, args.steps, args.repeats)
            senv.close()
        print(json.dumps(row), flush=True)
        record["rows"] = [r for r in record["rows"] if (r["task"], r["batch"]) != (task, batch)] + [row]
        save(record, args.out)


def measure_traffic(steps: int, repeats: int) -> dict[str, Any]:
    """Traffic at B = 2: our env over ShardedVectorEnv against TorchRL's ParallelEnv of one-episode native envs."""
    name, batch = "traffic_grid3x4", 2
    sharded = make_torchrl_env(name, batch, seed=0)  # one SUMO per worker process
    sharded_fps = rollout_rate(sharded, batch, steps, repeats)
    sharded.close()
    makers = [partial(NativeTorchRLEnv, name, None, seed=i) for i in range(batch)]
    # the parent's stacked spec carries no per-step masks: ActionMask carries the workers' over
    parallel = TransformedEnv(ParallelEnv(batch, makers), ActionMask(("agents", "action"), ("agents", "action_mask")))
    parallel_fps = rollout_rate(parallel, batch, steps, repeats)
    parallel.close()
    return {"task": name, "batch": batch, "sharded_vector_fps": sharded_fps, "parallel_env_fps": parallel_fps}


def save(record: dict[str, Any], out: Path) -> None:
    """Write ``record`` whole (a kill leaves the previous file)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record, indent=1) + "\n")
    tmp.replace(out)


def markdown(record: dict[str, Any]) -> str:
    lines = [
        "| task | B | native (frames/s) | VmasEnv (frames/s) | native / VMAS | SerialEnv + PettingZooWrapper "
        "| wrapper overhead |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in record["rows"]:
        vmas = r.get("vmas_fps")
        serial = r.get("serial_pettingzoo_fps")
        lines.append(
            f"| {r['task']} | {r['batch']:,} | {r['native_fps']:,.0f} | {vmas:,.0f} | {r['native_fps'] / vmas:.2f} "
            if vmas
            else f"| {r['task']} | {r['batch']:,} | {r['native_fps']:,.0f} | - | - "
        )
        lines[-1] += f"| {serial:,.0f} " if serial else "| - "
        lines[-1] += f"| {100 * r['overhead']:.1f} % |"
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=TASKS, choices=TASKS)
    parser.add_argument("--batch-sizes", nargs="+", type=int, default=[64, 1024, 4096])
    parser.add_argument("--steps", type=int, default=20, help="rollout length per repeat")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--serial-batch", type=int, default=64, help="the B of the SerialEnv column (0: none)")
    parser.add_argument("--no-vmas", action="store_true")
    parser.add_argument("--traffic", action="store_true", help="also ParallelEnv against ShardedVectorEnv")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--append", action="store_true", help="add to --out's rows (same task and B replaced)")
    parser.add_argument("--skip", nargs="*", default=[], help="task:B pairs to leave out")
    parser.add_argument("--markdown", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)  # VMAS on one thread, as our engine steps on one core
    record: dict[str, Any] = {"rows": []}
    if args.append and args.out.exists():  # measured in parts (pauses of the machine's other work)
        record = json.loads(args.out.read_text())
    session = {
        "when": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "load_before": os.getloadavg(),
        "tasks": args.tasks,
        "batch_sizes": args.batch_sizes,
    }
    record.update(
        machine=f"{platform.machine()}, {os.cpu_count()} cores",
        versions={p: metadata.version(p) for p in ("torch", "torchrl", "tensordict", "vmas", "pymunk")},
        steps=args.steps,
        repeats=args.repeats,
    )
    record.setdefault("sessions", []).append(session)
    for task in args.tasks:
        measure_task(task, args.batch_sizes, args, record)
    if args.traffic:
        record["traffic"] = measure_traffic(args.steps, args.repeats)
        print(json.dumps(record["traffic"]), flush=True)
    session["load_after"] = os.getloadavg()
    save(record, args.out)
    print(f"wrote {args.out}; load {session['load_before']} -> {session['load_after']}")
    if args.markdown:
        print(markdown(record))


if __name__ == "__main__":
    main()
