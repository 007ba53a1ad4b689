"""Env steps per second of ``learn`` for QMIX and CAID (or any ``--algos``) on the same task, in one run.

Both use the Table 2 defaults (8 envs, batch 128 episodes, one update per 8 episodes). Each
model first runs ``warmup`` steps, filling the buffer past one batch (no timing). Then the two
take turns, ``rounds`` times, each running ``steps`` more env steps of ``learn`` (collection and
updates together), in the order QMIX-CAID, then CAID-QMIX, and so on, so that a slow spell of
the machine falls on both. The ratio is taken within each round; the median round and the
ratio of the summed wall times are reported.

    python benchmarks/training_throughput.py --env cmarl_envs/Balance-v0 --steps 12000 --rounds 3
    python benchmarks/training_throughput.py --algos QMIX VDN QPLEX CWQMIX OWQMIX COLA ROMA RODE VMIX RIIT CAID

Prints the machine's load average (other jobs on the same cores slow both), steps/s of each
round, the time of one bare update (``train()`` alone, best of 3, after the last round), CAID's
wall-time ratio to QMIX (the issue's bar: <= 1.5), and the implied wall time of
``CAID(env).learn(1_000_000)`` (the bar: <= 30 minutes).

The projection is a short, early sample: the updates per env step are highest early on (short
balance episodes while the agents still drop the package) and fall as episodes lengthen, so it
overstates a whole run (QMIX on balance: 1,197 s of CPU projected from steps 14k-26k against 761 s
measured over the whole 1M, docs/benchmarks.md). ``benchmarks/training_profile.py`` measures whole runs.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import torch

import caid_algo
from caid_algo.common.off_policy import ValueDecomposition


def timed_learn(model: ValueDecomposition, steps: int) -> tuple[float, int]:
    """:return: seconds for ``steps`` more env steps of ``learn``, and the updates done in them."""
    updates = model.n_updates
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return time.perf_counter() - start, model.n_updates - updates


def bare_update(model: ValueDecomposition) -> float:
    """:return: the fastest of 3 bare updates (``train()`` alone on the filled buffer)."""
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        model.train()
        best = min(best, time.perf_counter() - start)
    return best


def load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="cmarl_envs/Balance-v0")
    parser.add_argument("--algos", nargs="+", default=["QMIX", "CAID"],
                        help="caid_algo class names; ratios are to the first (default: QMIX CAID)")  # fmt: skip
    parser.add_argument("--warmup", type=int, default=14_000, help="steps before timing (> 128 episodes)")
    parser.add_argument("--steps", type=int, default=12_000, help="timed env steps per model and round")
    parser.add_argument("--rounds", type=int, default=3, help="alternating timed rounds")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's own)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    device = torch.cuda.get_device_name() if torch.cuda.is_available() else platform.processor() or "cpu"
    print(f"# {args.env}, {args.rounds} rounds of {args.steps} timed steps after {args.warmup}, torch "
          f"{torch.__version__}, {device}, {torch.get_num_threads()} torch thread(s), {os.cpu_count()} cores, "
          f"load average {load()} (1/5/15 min)")  # fmt: skip
    models = {name: getattr(caid_algo, name)(args.env, seed=args.seed) for name in args.algos}
    first = args.algos[0]
    for model in models.values():
        model.learn(args.warmup)
    rates: dict[str, list[float]] = {name: [] for name in models}
    total = dict.fromkeys(models, 0.0)
    ratios: dict[str, list[float]] = {name: [] for name in models}
    for r in range(args.rounds):
        order = list(models) if r % 2 == 0 else list(reversed(models))
        walls = {}
        for name in order:
            walls[name], updates = timed_learn(models[name], args.steps)
            total[name] += walls[name]
            rates[name].append(args.steps / walls[name])
            print(f"round {r + 1} {name:6s} {rates[name][-1]:8.0f} steps/s  ({updates} updates, "
                  f"{walls[name] / max(updates, 1):.3f} s per update incl. collection)")  # fmt: skip
        for name in models:
            ratios[name].append(walls[name] / walls[first])
        print(f"round {r + 1} wall time / {first}'s: "
              + ", ".join(f"{n} {ratios[n][-1]:.2f}" for n in models if n != first)
              + f"  (load average {load()})")  # fmt: skip
    # a bare update exists for the off-policy classes (on-policy ones train on the batch they just collected)
    bare = {name: bare_update(m) for name, m in models.items() if isinstance(m, ValueDecomposition)}
    if bare:
        print("bare update: " + ", ".join(f"{n} {t:.3f} s" for n, t in bare.items()))
    for name in models:
        if name == first:
            continue
        print(
            f"{name} wall time / {first} wall time, median of {args.rounds} rounds: "
            f"{statistics.median(ratios[name]):.2f} (rounds: {', '.join(f'{x:.2f}' for x in ratios[name])}); "
            f"all rounds pooled: {total[name] / total[first]:.2f}" + (" (bar: <= 1.5)" if name == "CAID" else "")
        )
    for name in models:
        rate = statistics.median(rates[name])
        print(f"{name} learn(1_000_000) at its median rate ({rate:.0f} steps/s): {1_000_000 / rate / 60:.1f} min"
              + (" (bar: <= 30)" if name == "CAID" else ""))  # fmt: skip
    print(f"# load average at the end: {load()}")


if __name__ == "__main__":
    main()
