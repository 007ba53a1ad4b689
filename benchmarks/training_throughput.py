"""Env steps per second of ``learn`` for QMIX and CAID on the same task, in one run.

Both use the Table 2 defaults (8 envs, batch 128 episodes, one update per 8 episodes). The
first ``warmup`` steps fill the buffer past one batch (no timing); the timed part then runs
``steps`` more env steps, collection and updates together.

    python benchmarks/training_throughput.py --env cmarl_envs/Balance-v0 --steps 20000

Prints the machine's load average (other jobs on the same cores slow both), steps/s for each,
the time of one bare update (``train()`` alone, best of 3), CAID's
wall-time ratio to QMIX (the issue's bar: <= 1.5), and the
implied wall time of ``CAID(env).learn(1_000_000)`` (the bar: <= 30 minutes).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import torch

from caid_algo import CAID, QMIX


def measure(cls: type, env: str, warmup: int, steps: int, seed: int) -> tuple[float, float, int, float]:
    """:return: timed steps/s, seconds per update (collection included), updates done in the timed
    part, and the fastest of 3 bare updates (``train()`` alone on the filled buffer, less sensitive
    to other load on the machine)."""
    model = cls(env, seed=seed)
    model.learn(warmup)
    updates = model.n_updates
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    done = model.n_updates - updates
    bare = []
    for _ in range(3):
        t = time.perf_counter()
        model.train()
        bare.append(time.perf_counter() - t)
    return steps / wall, wall / max(done, 1), done, min(bare)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="cmarl_envs/Balance-v0")
    parser.add_argument("--warmup", type=int, default=14_000, help="steps before timing (> 128 episodes)")
    parser.add_argument("--steps", type=int, default=20_000, help="timed env steps")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.cuda.get_device_name() if torch.cuda.is_available() else platform.processor() or "cpu"
    load = "/".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"# {args.env}, {args.steps} timed steps after {args.warmup}, torch {torch.__version__}, {device}, "
          f"{args.threads} torch thread(s), {os.cpu_count()} cores, load average {load} (1/5/15 min)")  # fmt: skip
    results, bare = {}, {}
    for cls in (QMIX, CAID):
        sps, per_update, n, bare[cls.__name__] = measure(cls, args.env, args.warmup, args.steps, args.seed)
        results[cls.__name__] = sps
        print(f"{cls.__name__:5s} {sps:8.0f} steps/s  ({n} updates, {per_update:.3f} s per update incl. collection, "
              f"{bare[cls.__name__]:.3f} s per bare update)")  # fmt: skip
    ratio = results["QMIX"] / results["CAID"]
    print(f"CAID wall time / QMIX wall time: {ratio:.2f} (bar: <= 1.5); bare update: {bare['CAID'] / bare['QMIX']:.2f}")
    print(f"CAID learn(1_000_000) at this rate: {1_000_000 / results['CAID'] / 60:.1f} min (bar: <= 30)")
    print("# load average at the end: " + "/".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
