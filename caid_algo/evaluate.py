"""``python -m caid_algo.evaluate``: greedy episodes of a saved model on ``"train"`` and ``"test"`` contexts.

    python -m caid_algo.evaluate --algo QMIX --env cmarl_envs/Balance-v0 --model logs/balance__qmix__s0/final.zip

Prints one JSON object, ``{"train": {...}, "test": {...}}``: ``return_mean`` and the mean of
every scalar metric the env reports, as a run's ``final_train`` and ``final_test`` (same seeds
by default, so a run's final model reproduces its record with the same ``--episodes``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from caid_algo.experiment.cli import StoreDict, algo_name, positive_int
from caid_algo.experiment.spec import ALGOS, env_id_of


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m caid_algo.evaluate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--algo", required=True, type=algo_name, choices=ALGOS, help="the algorithm (any case: qmix)")
    p.add_argument("--env", required=True, help="a Gymnasium id or a cmarl task name")
    p.add_argument("--env-kwargs", nargs="+", action=StoreDict, default={}, metavar="KEY:VALUE")
    p.add_argument("--model", type=Path, required=True, help="a model file (final.zip, or a checkpoint's model.zip)")
    p.add_argument("--episodes", type=positive_int, default=100, help="greedy episodes on each context distribution")
    p.add_argument("--n-envs", type=positive_int, default=8, help="env copies evaluating in parallel")
    p.add_argument("--contexts", nargs="+", choices=("train", "test"), default=["train", "test"])
    return p


def main(argv: list[str] | None = None) -> int:
    import caid_algo
    from caid_algo.experiment.run import FINAL_SEED, TEST_SEED, make_vec
    from caid_algo.experiment.spec import RunSpec

    p = build_parser()
    args = p.parse_args(argv)
    if not args.model.is_file():
        p.error(f"--model {str(args.model)!r}: no such file")
    if "context_distribution" in args.env_kwargs:
        p.error("--env-kwargs: context_distribution is set by --contexts")
    spec = RunSpec(args.algo, env_id_of(args.env), 0, 0, env_kwargs=args.env_kwargs, n_envs=args.n_envs)
    try:
        model = getattr(caid_algo, args.algo).load(str(args.model), device="cpu")
    except ValueError as err:  # another algorithm's file (the message says which), a damaged one
        p.error(f"--model: {err}")
    out = {}
    for dist in args.contexts:
        try:
            env = make_vec(spec, dist)
        except Exception as err:  # gymnasium's unknown id, the env's own checks of its kwargs
            p.error(f"--env {spec.env_id!r} / --env-kwargs {spec.env_kwargs}: {type(err).__name__}: {err}")
        try:
            out[dist] = model.evaluate(args.episodes, env=env, seed=FINAL_SEED if dist == "train" else TEST_SEED)
        except ValueError as err:  # spaces that do not fit
            p.error(f"--env {spec.env_id!r}: {err}")
        finally:
            env.close()
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
