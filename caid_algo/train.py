"""``python -m caid_algo.train``: one run from the command line, with RL Baselines3 Zoo's options.

    python -m caid_algo.train --algo CAID --env cmarl_envs/Balance-v0 --seed 0 -n 1000000
    python -m caid_algo.train --algo QMIX --env balance --env-kwargs permute_agents:True \\
        --hyperparams learning_rate:0.0005 n_envs:1 --eval-freq 20000 --save-freq 50000 -tb logs/tb
    python -m caid_algo.train --algo QMIX --env balance -conf hyperparams/qmix.yml   # RL Zoo's YAML layout
    python -m caid_algo.train ... --resume        # after an interruption: from the newest checkpoint

The run (``caid_algo.experiment``) trains on ``"train"`` contexts, takes a greedy evaluation
curve on ``"train"`` contexts every ``--eval-freq`` steps, checkpoints every ``--save-freq`` steps
and ends with ``--final-episodes`` greedy episodes on ``"train"`` and on ``"test"`` contexts.
Where everything goes (printed at the start and the end)::

    <log-folder>/<run>/step-N/         the newest checkpoint: model.zip, replay_buffer.zip, progress.json
    <log-folder>/<run>/final.zip       the final model (python -m caid_algo.evaluate reads it)
    <log-folder>/results/<run>.json    the result record (python benchmarks/study_report.py --results ...)

``<run>`` is ``<name>__s<seed>``, ``<name>`` being ``--name`` or ``<task>__<algo>``. A run whose
folder has checkpoints continues only with ``--resume``; a finished run is not trained again.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from caid_algo.experiment.cli import (
    StoreDict,
    algo_name,
    check_buildable,
    check_folder,
    check_hyperparam_names,
    load_conf,
    positive_int,
    seed_int,
    split_run_settings,
)
from caid_algo.experiment.spec import ALGOS, RunSpec, env_id_of

DEFAULT_TIMESTEPS = 1_000_000


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m caid_algo.train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--algo", required=True, type=algo_name, choices=ALGOS, help="the algorithm (any case: qmix)")
    p.add_argument("--env", required=True, help="a Gymnasium id (cmarl_envs/Balance-v0) or a cmarl task name")
    p.add_argument(
        "--env-kwargs",
        nargs="+",
        action=StoreDict,
        default={},
        metavar="KEY:VALUE",
        help="env arguments, e.g. permute_agents:False max_cycles:100",
    )
    p.add_argument("--seed", type=seed_int, default=0, help="the run's seed (0 to 2**32 - 1)")
    p.add_argument(
        "-n",
        "--n-timesteps",
        type=positive_int,
        default=None,
        help=f"env steps to train (default: the conf file's n_timesteps, else {DEFAULT_TIMESTEPS:,})",
    )
    p.add_argument(
        "--hyperparams",
        nargs="+",
        action=StoreDict,
        default={},
        metavar="KEY:VALUE",
        help="constructor arguments (learning_rate:0.0005 ...) and n_envs:N; override the conf file",
    )
    p.add_argument("-conf", "--conf-file", type=Path, default=None, help="a YAML or JSON file of hyperparameters")
    p.add_argument("--eval-freq", type=positive_int, default=20_000, help="env steps between curve points")
    p.add_argument("--eval-episodes", type=positive_int, default=32, help="greedy episodes per curve point")
    p.add_argument(
        "--final-episodes",
        type=positive_int,
        default=100,
        help='greedy episodes of the final evaluation, on "train" and on "test" contexts',
    )
    p.add_argument("--save-freq", type=positive_int, default=50_000, help="env steps between checkpoints")
    p.add_argument("-tb", "--tensorboard-log", default=None, help="tensorboard folder")
    p.add_argument("-f", "--log-folder", type=Path, default=Path("logs"), help="where runs and results go")
    p.add_argument("--results", type=Path, default=None, help="result files' folder (default <log-folder>/results)")
    p.add_argument("--name", default="", help="the run's setting name (default <task>__<algo>)")
    p.add_argument("--group", default="runs", help="report group recorded with the result")
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in the run's folder")
    p.add_argument("--device", default="auto", help="auto (CUDA where present), cpu, cuda or cuda:<index>")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads")
    p.add_argument("--verbose", type=int, default=0, choices=(0, 1), help="1 prints SB3's table")
    return p


def spec_from_args(args: argparse.Namespace) -> RunSpec:
    """The run the arguments describe (conf file, then ``--hyperparams``, then the explicit options).

    :raises ValueError, TypeError: naming the option at fault.
    """
    env_id = env_id_of(args.env)
    conf: dict[str, Any] = load_conf(args.conf_file, env_id) if args.conf_file else {}
    conf_option = f"--conf-file {str(args.conf_file)!r}"
    conf_run, conf_kwargs = split_run_settings(conf, conf_option)
    check_hyperparam_names(args.algo, conf_kwargs, conf_option)
    cli_run, cli_kwargs = split_run_settings(args.hyperparams)
    check_hyperparam_names(args.algo, cli_kwargs)
    run, algo_kwargs = {**conf_run, **cli_run}, {**conf_kwargs, **cli_kwargs}
    env_kwargs = {**conf_run.get("env_kwargs", {}), **cli_run.get("env_kwargs", {}), **args.env_kwargs}
    if "context_distribution" in env_kwargs:
        raise ValueError('--env-kwargs: context_distribution is set by the run ("train" to train, both to evaluate)')
    budget = args.n_timesteps or run.get("n_timesteps", DEFAULT_TIMESTEPS)
    try:
        return RunSpec(args.algo, env_id, args.seed, budget, env_kwargs=env_kwargs, algo_kwargs=algo_kwargs,
                       n_envs=run.get("n_envs", 8), eval_every=args.eval_freq, eval_episodes=args.eval_episodes,
                       final_episodes=args.final_episodes, checkpoint_every=args.save_freq, cell=args.name,
                       group=args.group)  # fmt: skip
    except (TypeError, ValueError) as err:

        def source(key: str) -> str:  # where a run setting came from: --hyperparams overrides the conf file
            return "--hyperparams" if key in cli_run else conf_option

        budget_option = "-n/--n-timesteps" if args.n_timesteps else f"{source('n_timesteps')} n_timesteps"
        option = {"seed": "--seed", "budget": budget_option, "n_envs": f"{source('n_envs')} n_envs", "cell": "--name"}
        name = str(err).split(" ", 1)[0]
        raise type(err)(f"{option.get(name, name)}: {err}") from None


def main(argv: list[str] | None = None) -> int:
    from caid_algo.common.checks import check_device
    from caid_algo.experiment.checkpoints import Checkpoints
    from caid_algo.experiment.record import result_path, summary
    from caid_algo.experiment.run import FINAL_MODEL, InterruptWatch, execute

    parser = build_parser()
    args = parser.parse_args(argv)
    results = args.results or args.log_folder / "results"
    try:
        check_device("--device", args.device)
        check_folder("-f/--log-folder", args.log_folder)
        check_folder("--results", results)
        if args.tensorboard_log:
            check_folder("-tb/--tensorboard-log", args.tensorboard_log)
        spec = spec_from_args(args)
        check_buildable(spec)
    except (TypeError, ValueError) as err:
        parser.error(str(err))
    out, run_folder = result_path(results, spec.name), args.log_folder / spec.name
    if out.exists():
        print(f"{spec.name} has finished already: {out} (delete it to train again)")
        return 0
    newest = Checkpoints(run_folder).newest()
    if newest is not None and not args.resume:
        parser.error(f"{run_folder} holds checkpoint {newest.name}: pass --resume to continue it, or choose "
                     "another --name, --seed or --log-folder")  # fmt: skip
    print(f"run {spec.name}: checkpoints in {run_folder}/, result to {out}"
          + (f", tensorboard logs in {args.tensorboard_log}/" if args.tensorboard_log else ""), flush=True)  # fmt: skip
    try:
        with InterruptWatch() as watch:
            record = execute(spec, results, args.log_folder, hooks=watch, torch_threads=args.threads,
                             tensorboard_log=args.tensorboard_log, verbose=args.verbose,
                             device=args.device)  # fmt: skip
    except KeyboardInterrupt:
        newest = Checkpoints(run_folder).newest()
        where = f"the newest checkpoint is {newest}" if newest else "no checkpoint was written yet"
        print(f"\ninterrupted: {where}; rerun with --resume to continue", file=sys.stderr, flush=True)
        return 130
    print(summary(record))
    print(f"final model: {run_folder / FINAL_MODEL}\nresult: {out}")
    print(f"newest checkpoint: {Checkpoints(run_folder).newest()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
