"""CAID against QMIX, VDN and QPLEX on one task, same seed and budget: a table of greedy returns.

    python examples/compare_baselines.py --env cmarl_envs/Balance-v0 --steps 20000

A quick side-by-side, not a benchmark (one seed; the issue's ``benchmarks/learning.py``
is the measured comparison). ``--batch-size`` is 32 (Table 2: 128) so updates start early.
"""

from __future__ import annotations

import argparse
import time

import torch

from caid_algo import CAID, QMIX, QPLEX, VDN


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="cmarl_envs/Balance-v0")
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--eval-episodes", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (small nets gain little from more)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    print(f"{args.env}, {args.steps} steps, seed {args.seed}")
    print(f"{'algorithm':10s} {'greedy return':>13s} {'steps/s':>8s}  other metrics")
    for cls in (CAID, QMIX, VDN, QPLEX):
        model = cls(args.env, batch_size=args.batch_size, seed=args.seed)
        start = time.perf_counter()
        model.learn(args.steps)
        sps = args.steps / (time.perf_counter() - start)
        result = model.evaluate(args.eval_episodes, seed=10_000)
        ret = result.pop("return_mean")
        extra = ", ".join(f"{k} {v:.2f}" for k, v in result.items())
        print(f"{cls.__name__:10s} {ret:13.2f} {sps:8.0f}  {extra}")


if __name__ == "__main__":
    main()
