"""``python -m caid_algo.sweep``: algorithms x envs x env kwargs x seeds x hyperparameters on Ray Tune.

    python -m caid_algo.sweep --algos QMIX CAID --envs balance passage --seeds 0 1 2 -n 1000000
    python -m caid_algo.sweep --algos QMIX --envs balance --seeds 0 1 -n 1000000 --grid learning_rate:[0.001,0.0005] \\
        --env-grid permute_agents:[True,False] --hyperparams n_envs:1
    RAY_ADDRESS=ray://head:10001 python -m caid_algo.sweep ...     # or --address: an existing cluster

Each run is one trial (:mod:`caid_algo.experiment.tune_trial`) with ``--cpus-per-trial`` CPUs and
``--gpus-per-trial`` GPUs (default: none where the cluster has none, else its GPUs shared
among the trials its CPUs can run at once). Every evaluation is reported to Tune; every
checkpoint goes through Tune, and ``FailureConfig(max_failures=...)`` restarts a trial whose
worker or node died from its last checkpoint. The driver writes one result file per finished
run, ``<results>/<run>.json`` (the study's format: ``python benchmarks/study_report.py
--results <results>``); runs that have one are skipped on a rerun. ``ray.init()`` starts Ray
on this machine unless ``--address`` or ``RAY_ADDRESS`` names a cluster. Tune's experiment
(checkpoints, logs, the final models) lies under ``<log-folder>/tune/<name>``.

Needs Ray Tune: ``pip install "cmarl[ray]"``. A hyperparameter search with Tune's search space
and ASHA: ``examples/sweep_asha.py``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import socket
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from caid_algo.common.checks import check_int, check_real
from caid_algo.experiment.cli import (
    StoreDict,
    algo_name,
    check_buildable,
    check_folder,
    check_hyperparam_names,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    restart_count,
    seed_int,
    split_run_settings,
)
from caid_algo.experiment.record import result_path, source_commit
from caid_algo.experiment.spec import ALGOS, RunSpec, env_id_of

INSTALL_HINT = 'caid_algo.sweep needs Ray Tune: pip install "cmarl[ray]" (or pip install "ray[tune]")'


def import_tune() -> Any:
    """``ray.tune``, or an ``ImportError`` that says how to install it."""
    try:
        from ray import tune
    except ImportError as err:
        raise ImportError(f"{INSTALL_HINT} ({err})") from None
    return tune


def grid(
    algos: Sequence[str],
    envs: Sequence[str],
    seeds: Sequence[int],
    budget: int,
    *,
    env_kwargs: dict[str, Any] | None = None,
    env_grid: dict[str, list[Any]] | None = None,
    hyperparams: dict[str, Any] | None = None,
    hyperparam_grid: dict[str, list[Any]] | None = None,
    **spec_kwargs: Any,
) -> list[RunSpec]:
    """Every run of the product ``algos x envs x env_grid x hyperparam_grid x seeds``.

    Grid values join the cell's name (``balance__qmix__learning_rate=0.001``), so every run has its own files.

    :param spec_kwargs: the other :class:`RunSpec` fields (``n_envs``, ``eval_every``, ...).
    :raises ValueError: for a grid axis that is not a non-empty list.
    """
    axes = {**(env_grid or {}), **(hyperparam_grid or {})}
    for key, values in axes.items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"grid {key!r} must be a non-empty list of values, got {values!r}")
    env_keys, hp_keys = list(env_grid or {}), list(hyperparam_grid or {})
    specs = []
    for algo, env in itertools.product(algos, envs):
        env_id = env_id_of(env)
        for env_vals in itertools.product(*(env_grid[k] for k in env_keys)) if env_keys else [()]:
            for hp_vals in itertools.product(*(hyperparam_grid[k] for k in hp_keys)) if hp_keys else [()]:
                picked = dict(zip(env_keys + hp_keys, (*env_vals, *hp_vals)))
                base = RunSpec(algo, env_id, 0, budget, **spec_kwargs)
                cell = "__".join([base.cell, *(f"{k}={v}" for k, v in picked.items())])
                for seed in seeds:
                    specs.append(RunSpec(
                        algo, env_id, seed, budget, env_kwargs={**(env_kwargs or {}), **dict(zip(env_keys, env_vals))},
                        algo_kwargs={**(hyperparams or {}), **dict(zip(hp_keys, hp_vals))}, cell=cell,
                        **spec_kwargs))  # fmt: skip
    return specs


def _gpus_per_trial(cpus_per_trial: float) -> float:
    """No GPU where the cluster has none; else its GPUs shared among the trials its CPUs run at once (at most 1)."""
    import ray

    resources = ray.cluster_resources()
    gpus, cpus = resources.get("GPU", 0.0), resources.get("CPU", 1.0)
    return 0.0 if gpus == 0 else min(1.0, gpus / max(1.0, cpus // cpus_per_trial))


def run_sweep(
    specs: Sequence[RunSpec],
    results: str | Path,
    log_folder: str | Path = "sweeps",
    *,
    name: str = "sweep",
    cpus_per_trial: float = 1,
    gpus_per_trial: float | None = None,
    max_failures: int = 3,
    max_concurrent: int = 0,
    address: str | None = None,
    num_cpus: int | None = None,
    callbacks: Sequence[Any] = (),
    verbose: int = 1,
) -> list[dict[str, Any]]:
    """Run every spec without a result file as one Ray Tune trial; write each finished run's result file.

    :param specs: the runs (:func:`grid`).
    :param results: the folder of result files; runs that have one are skipped.
    :param log_folder: Tune's storage goes under ``<log_folder>/tune`` (on a cluster: a path every node shares,
        or a cloud URI given as ``log_folder``).
    :param name: Tune's experiment name.
    :param cpus_per_trial: CPUs each trial reserves (and torch threads it uses).
    :param gpus_per_trial: GPUs each trial reserves; None: see :func:`_gpus_per_trial`.
    :param max_failures: restarts of a trial whose worker died, each from its last checkpoint.
    :param max_concurrent: trials at a time (0: as many as the resources allow).
    :param address: a Ray cluster (default ``RAY_ADDRESS``, else Ray starts here).
    :param num_cpus: CPUs of a Ray started here (default all).
    :param callbacks: more Tune callbacks (run on the driver).
    :param verbose: Tune's verbosity.
    :return: the records written, in the order the trials finished.
    """
    tune = import_tune()
    import ray

    cpus_per_trial = check_real("cpus_per_trial", cpus_per_trial, low=0, low_open=True)
    if gpus_per_trial is not None:
        gpus_per_trial = check_real("gpus_per_trial", gpus_per_trial, low=0)
    max_failures = check_int("max_failures", max_failures, low=-1)  # Tune's -1: restart without limit
    max_concurrent = check_int("max_concurrent", max_concurrent, low=0)
    check_unique_names(specs)
    todo = [s for s in specs if not result_path(results, s.name).exists()]
    print(f"{len(specs) - len(todo)} of {len(specs)} runs have a result file in {results} and are skipped", flush=True)
    if not todo:
        return []
    if not ray.is_initialized():
        connect(address, num_cpus)
    gpus = _gpus_per_trial(cpus_per_trial) if gpus_per_trial is None else gpus_per_trial
    from caid_algo.experiment.tune_trial import record_writer, trial

    writer = record_writer(results)
    storage = str(log_folder) if "://" in str(log_folder) else str(Path(log_folder, "tune").resolve())
    tuner = tune.Tuner(
        tune.with_resources(trial, {"cpu": cpus_per_trial, "gpu": gpus}),
        param_space={
            "spec": tune.grid_search([s.to_dict() for s in todo]),
            "commit": source_commit(),
            "torch_threads": max(1, int(cpus_per_trial)),
        },  # fmt: skip
        tune_config=tune.TuneConfig(
            max_concurrent_trials=max_concurrent or None,
            trial_name_creator=lambda t: _run_of(t.config),
            trial_dirname_creator=lambda t: _run_of(t.config),
        ),
        run_config=tune.RunConfig(
            name=name,
            storage_path=storage,
            verbose=verbose,
            callbacks=[writer, *callbacks],
            failure_config=tune.FailureConfig(max_failures=max_failures),
            checkpoint_config=tune.CheckpointConfig(num_to_keep=1),
        ),
    )
    grid_result = tuner.fit()
    failed = {_run_of(r.config): r.error for r in grid_result if r.error is not None}
    print(f"{len(writer.written)} result files written to {results}; Tune's experiment: {Path(storage, name)}")
    if failed:
        first, error = next(iter(failed.items()))
        print(f"{len(failed)} trial(s) failed after their restarts: {sorted(failed)}; {first}: {error!r}",
              file=sys.stderr)  # fmt: skip
    return [json.loads(p.read_text()) for p in writer.written]


def check_unique_names(specs: Sequence[RunSpec]) -> None:
    """:raises ValueError: where two runs share a name (they would share their result file and checkpoints)."""
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        shared = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"two runs share a name: {shared} (an algorithm, env or seed given twice?)")


def connect(address: str | None = None, num_cpus: int | None = None) -> None:
    """``ray.init``: the cluster at ``address`` (default ``RAY_ADDRESS``), else a Ray started on this machine.

    An address is tried first with a plain TCP connection (5 s), so that a wrong one fails at once
    with what was tried, not after Ray's own retries with a message about something else.

    :raises ConnectionError: naming the address, where no cluster answers there or Ray refuses to start.
    """
    import ray

    target = address or os.environ.get("RAY_ADDRESS")
    where = "a local Ray" if not target else f"the Ray cluster at {target!r}"
    if target and target not in ("auto", "local"):
        host, sep, port = target.removeprefix("ray://").rpartition(":")
        if not sep or not host or not port.isdigit():
            raise ConnectionError(f"{target!r} is not a Ray address: expected host:port, ray://host:port or auto")
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=5).close()  # [::1]:6379 too
        except OSError as err:
            raise ConnectionError(
                f"no Ray cluster answers at {target!r} ({type(err).__name__}: {err}); start one there with "
                "`ray start --head`, or leave --address and RAY_ADDRESS unset to run Ray on this machine"
            ) from None
    try:
        ray.init(address=target, num_cpus=num_cpus, include_dashboard=False)
    except (ConnectionError, RuntimeError, ValueError, TimeoutError) as err:  # Ray's own, in Ray's words
        raise ConnectionError(f"cannot start or reach {where}: {type(err).__name__}: {err}") from None


def _run_of(config: dict[str, Any]) -> str:
    """A trial's name and folder: its run's (the hyperparameters a search draws are added by the trial)."""
    return RunSpec.from_dict(config["spec"]).name


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m caid_algo.sweep", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--algos", nargs="+", required=True, type=algo_name, choices=ALGOS, help="any case: qmix")
    p.add_argument("--envs", nargs="+", required=True, help="Gymnasium ids or cmarl task names")
    p.add_argument("--seeds", nargs="+", type=seed_int, default=[0, 1, 2])
    p.add_argument("-n", "--n-timesteps", type=positive_int, required=True, help="env steps per run")
    p.add_argument("--env-kwargs", nargs="+", action=StoreDict, default={}, metavar="KEY:VALUE")
    p.add_argument(
        "--env-grid",
        nargs="+",
        action=StoreDict,
        default={},
        metavar="KEY:[V1,V2]",
        help="env arguments to sweep over, each a list",
    )
    p.add_argument(
        "--hyperparams",
        nargs="+",
        action=StoreDict,
        default={},
        metavar="KEY:VALUE",
        help="constructor arguments for every run, and n_envs:N",
    )
    p.add_argument(
        "--grid",
        nargs="+",
        action=StoreDict,
        default={},
        metavar="KEY:[V1,V2]",
        help="hyperparameters to sweep over, each a list",
    )
    p.add_argument("--eval-freq", type=positive_int, default=20_000)
    p.add_argument("--eval-episodes", type=positive_int, default=32)
    p.add_argument("--final-episodes", type=positive_int, default=100)
    p.add_argument("--save-freq", type=positive_int, default=50_000)
    p.add_argument("-f", "--log-folder", default="sweeps", help="Tune's storage goes under <log-folder>/tune")
    p.add_argument("--results", type=Path, default=None, help="result files (default <log-folder>/results)")
    p.add_argument("--name", default="sweep", help="Tune's experiment name")
    p.add_argument("--group", default="sweep", help="report group recorded with each result")
    p.add_argument("--cpus-per-trial", type=positive_float, default=1.0, help="CPUs each trial reserves (> 0)")
    p.add_argument("--gpus-per-trial", type=nonnegative_float, default=None, help="GPUs each trial reserves (>= 0)")
    p.add_argument(
        "--max-failures",
        type=restart_count,
        default=3,
        help="restarts of a trial, each from its last checkpoint (-1: without limit)",
    )
    p.add_argument("--max-concurrent", type=nonnegative_int, default=0, help="trials at a time (0: as resources allow)")
    p.add_argument("--address", default=None, help="a Ray cluster's address (default RAY_ADDRESS, else local)")
    p.add_argument("--num-cpus", type=positive_int, default=None, help="CPUs of a local Ray (default all)")
    return p


def specs_from_args(args: argparse.Namespace) -> list[RunSpec]:
    """The runs the arguments describe, each built once (env and model) to check it before Ray starts.

    :raises ValueError: naming the option at fault (and the run, where one run's settings fail).
    """
    run, fixed = split_run_settings(args.hyperparams)
    if set(run) - {"n_envs"}:
        raise ValueError(f"--hyperparams: {sorted(set(run) - {'n_envs'})} are options here (-n, --env-kwargs)")
    if "context_distribution" in {**args.env_kwargs, **args.env_grid}:
        raise ValueError('--env-kwargs/--env-grid: context_distribution is set by the run ("train" to train, '
                         "both to evaluate)")  # fmt: skip
    for algo in args.algos:
        check_hyperparam_names(algo, fixed)
        check_hyperparam_names(algo, args.grid, "--grid")
    try:
        specs = grid(args.algos, args.envs, args.seeds, args.n_timesteps, env_kwargs=args.env_kwargs,
                     env_grid=args.env_grid, hyperparams=fixed, hyperparam_grid=args.grid,
                     n_envs=run.get("n_envs", 8), eval_every=args.eval_freq, eval_episodes=args.eval_episodes,
                     final_episodes=args.final_episodes, checkpoint_every=args.save_freq, group=args.group)  # fmt: skip
    except (TypeError, ValueError) as err:
        option = {"seed": "--seeds", "n_envs": "--hyperparams n_envs", "grid": "--grid/--env-grid"}
        key = str(err).split(" ", 1)[0]
        raise ValueError(f"{option.get(key, key)}: {err}") from None
    check_unique_names(specs)
    built: set[str] = set()
    for spec in specs:  # one build per setting: the seeds of a setting differ in nothing that a build checks
        setting = json.dumps([spec.algo, spec.env_id, spec.env_kwargs, spec.algo_kwargs], sort_keys=True, default=repr)
        if setting in built:
            continue
        built.add(setting)
        try:
            check_buildable(spec, "--envs / --env-kwargs / --env-grid", "--hyperparams / --grid")
        except ValueError as err:
            raise ValueError(f"run {spec.cell}: {err}") from None
    return specs


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    results = args.results or Path(args.log_folder) / "results"
    try:  # every run is built and checked first: a mistake costs no Ray start and no trial
        if "://" not in str(args.log_folder):  # a cloud URI is Tune's to check
            check_folder("-f/--log-folder", args.log_folder)
        check_folder("--results", results)
        specs = specs_from_args(args)
    except (TypeError, ValueError) as err:
        parser.error(str(err))
    try:
        import_tune()
    except ImportError as err:
        parser.exit(2, f"{parser.prog}: error: {err}\n")
    try:
        run_sweep(specs, results, args.log_folder, name=args.name, cpus_per_trial=args.cpus_per_trial,
                  gpus_per_trial=args.gpus_per_trial, max_failures=args.max_failures,
                  max_concurrent=args.max_concurrent, address=args.address, num_cpus=args.num_cpus)  # fmt: skip
    except ConnectionError as err:
        option = "--address" if args.address else "RAY_ADDRESS" if os.environ.get("RAY_ADDRESS") else "Ray"
        parser.exit(2, f"{parser.prog}: error: {option}: {err}\n")
    failed = [s.name for s in specs if not result_path(results, s.name).exists()]
    if failed:
        print(f"{parser.prog}: {len(failed)} of {len(specs)} runs failed (no result file in {results}): {failed}; "
              "their errors are in the output above and in Tune's logs", file=sys.stderr)  # fmt: skip
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
