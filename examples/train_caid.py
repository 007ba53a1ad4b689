"""Train CAID on a cmarl task for a short while, print its learning curve and save the model.

    python examples/train_caid.py                       # protoss_5_vs_5, 30k steps, about a minute on 2 cores
    python examples/train_caid.py --env cmarl_envs/Balance-v0 --steps 100000 --batch-size 128

The default task is the skirmish family's ``protoss_5_vs_5`` (SMACv2-style: unit types and
start layouts drawn per episode, agent names shuffled over the units), where the greedy
return climbs visibly within 30,000 steps (from about 5 to 12-14; a random policy gets about 4).
Physics tasks such as Balance need about 100,000 steps before the curve leaves the random
level (``docs/results.md``).

The defaults are the paper's Table 2 except ``--batch-size`` (32 here, 128 in the paper) so
that updates start after 32 episodes rather than 128. Every ``--eval-every`` steps the
script prints the mean training return of the last 100 episodes and a greedy evaluation.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from caid_algo import CAID


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="cmarl_envs/Protoss5Vs5-v0", help="a Gymnasium id of cmarl_envs")
    parser.add_argument("--steps", type=int, default=30_000, help="env steps in all")
    parser.add_argument("--eval-every", type=int, default=5_000, help="env steps between evaluations")
    parser.add_argument("--batch-size", type=int, default=32, help="episodes per update (Table 2: 128)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (small nets gain little from more)")
    parser.add_argument("--save", default="caid_model.zip", help="where to save the trained model")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    model = CAID(args.env, batch_size=args.batch_size, seed=args.seed)
    print(f"{'steps':>8} {'episodes':>8} {'updates':>7} {'train return':>12} {'greedy return':>13} {'epsilon':>7}")
    while model.num_timesteps < args.steps:
        model.learn(min(args.eval_every, args.steps - model.num_timesteps), reset_num_timesteps=False)
        train_return = np.mean([e["r"] for e in model.ep_info_buffer]) if model.ep_info_buffer else float("nan")
        greedy = model.evaluate(n_episodes=8, seed=10_000)["return_mean"]
        print(
            f"{model.num_timesteps:8d} {model.n_episodes:8d} {model.n_updates:7d} {train_return:12.2f} "
            f"{greedy:13.2f} {model.exploration_rate:7.3f}"
        )
    model.save(args.save)
    print(f"saved to {args.save}; reload with CAID.load({args.save!r})")


if __name__ == "__main__":
    main()
