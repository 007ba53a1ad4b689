"""A hyperparameter search on Ray Tune: a search space over QMIX's learning rate and TD(lambda), ASHA on the curve.

Every trial is one run of ``caid_algo.experiment`` (the trainable of ``caid_algo.sweep``): it
reports each greedy evaluation (``steps``, ``return_mean``) to Tune, so ASHA stops the trials
whose curve falls behind at each rung; trials that reach the budget write their result files.

    pip install "cmarl[ray]"
    python examples/sweep_asha.py --samples 16 --steps 200000          # about 1 CPU-hour
    python examples/sweep_asha.py --samples 2 --steps 2000 --n-envs 1   # a smoke test, a minute
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ray import tune
from ray.tune.schedulers import ASHAScheduler

from caid_algo.experiment import RunSpec, source_commit
from caid_algo.experiment.tune_trial import record_writer, trial


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", default="QMIX")
    parser.add_argument("--env", default="cmarl_envs/Balance-v0")
    parser.add_argument("--samples", type=int, default=16, help="hyperparameter draws")
    parser.add_argument("--steps", type=int, default=200_000, help="budget of a trial that ASHA keeps")
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--log-folder", type=Path, default=Path("sweeps/asha"))
    args = parser.parse_args()
    every = max(args.steps // 8, 1)  # eight curve points: ASHA's rungs fall on them
    base = RunSpec(
        args.algo,
        args.env,
        seed=0,
        budget=args.steps,
        n_envs=args.n_envs,
        eval_every=every,
        eval_episodes=16,
        final_episodes=32,
        checkpoint_every=args.steps // 2 or 1,
        group="asha",
    )
    space = {
        "spec": base.to_dict(),
        "hparams": {"learning_rate": tune.loguniform(1e-4, 3e-3), "td_lambda": tune.choice([0.4, 0.6, 0.8])},
        "commit": source_commit(),
    }
    asha = ASHAScheduler(time_attr="steps", max_t=args.steps, grace_period=max(every * 2, 1), reduction_factor=2)
    tuner = tune.Tuner(
        tune.with_resources(trial, {"cpu": 1}),
        param_space=space,
        tune_config=tune.TuneConfig(metric="return_mean", mode="max", scheduler=asha, num_samples=args.samples),
        run_config=tune.RunConfig(
            name="asha",
            storage_path=str((args.log_folder / "tune").resolve()),
            callbacks=[record_writer(args.log_folder / "results")],
            failure_config=tune.FailureConfig(max_failures=2),
            verbose=1,
        ),
    )
    best = tuner.fit().get_best_result(metric="return_mean", mode="max", scope="last")
    print(
        f"best: {best.config['hparams']} return_mean {best.metrics['return_mean']:.3f} at {best.metrics['steps']} "
        f"steps; result files of the trials that finished: {args.log_folder / 'results'}"
    )


if __name__ == "__main__":
    main()
