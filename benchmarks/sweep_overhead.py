"""Ray Tune's overhead per trial (issue 14): the same runs through ``caid_algo.sweep`` and through plain processes.

Both sides run the same specs (QMIX on Balance, Table 2 defaults, eight envs, one torch thread
each) two at a time, back to back in one command: plain processes (a spawn ``Pool`` of 2, as
``benchmarks/study.py`` runs) first, then a sweep on a local Ray with 2 CPUs, its start-up
included. Printed: the wall time of each, their ratio, the overhead per trial, and the mean
training time inside the runs (Ray's per-step cost, apart from its start-up).

    python benchmarks/sweep_overhead.py --steps 50000 --runs 4
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from caid_algo.experiment import RunSpec, execute  # noqa: E402


def specs(steps: int, runs: int) -> list[RunSpec]:
    every = max(steps // 2, 1)
    return [RunSpec("QMIX", "cmarl_envs/Balance-v0", seed, steps, eval_every=every, eval_episodes=8,
                    final_episodes=16, checkpoint_every=every) for seed in range(runs)]  # fmt: skip


def _plain(job: tuple[RunSpec, str]) -> float:
    spec, folder = job
    return execute(spec, None, folder, torch_threads=1)["train_seconds"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--runs", type=int, default=4)
    args = parser.parse_args()
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[var] = "1"
    todo, tmp = specs(args.steps, args.runs), Path(tempfile.mkdtemp(prefix="sweep-overhead-"))
    print("load before:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip(), flush=True)
    start = time.perf_counter()
    with mp.get_context("spawn").Pool(2, maxtasksperchild=1) as pool:
        plain_train = pool.map(_plain, [(s, str(tmp / "plain")) for s in todo])
    plain = time.perf_counter() - start
    print(f"plain processes: {plain:.1f} s", flush=True)
    import ray

    from caid_algo.sweep import run_sweep

    start = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    init = time.perf_counter() - start
    records = run_sweep(todo, tmp / "results", tmp, verbose=0)
    ray_wall = time.perf_counter() - start
    ray_train = [r["train_seconds"] for r in records]
    print("load after:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    waves = -(-len(todo) // 2)
    print(f"{len(todo)} runs x {args.steps:,} steps, 2 at a time")
    print(f"plain processes: {plain:.1f} s wall, mean train {sum(plain_train) / len(todo):.1f} s per run")
    print(
        f"Ray Tune sweep:  {ray_wall:.1f} s wall ({init:.1f} s of it ray.init), "
        f"mean train {sum(ray_train) / len(todo):.1f} s per run"
    )
    print(f"ratio Ray / plain: {ray_wall / plain:.3f} wall, {sum(ray_train) / sum(plain_train):.3f} in-run training")
    print(
        f"overhead: {ray_wall - plain:.1f} s in all ({(ray_wall - plain) / plain * 100:.1f} %), "
        f"{(ray_wall - init - plain) / waves:.1f} s per trial (of {waves} waves) besides ray.init"
    )


if __name__ == "__main__":
    main()
