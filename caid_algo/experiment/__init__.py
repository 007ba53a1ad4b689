"""Runs as experiments: a run's spec, its checkpoints, its training with evaluations, its result record.

One implementation behind ``benchmarks/study.py``, ``python -m caid_algo.train`` and the trials
of ``python -m caid_algo.sweep``.

>>> from caid_algo.experiment import RunSpec, execute
>>> spec = RunSpec("QMIX", "cmarl_envs/Balance-v0", seed=0, budget=3000, n_envs=1)  # doctest: +SKIP
>>> record = execute(spec, results="results", checkpoints="checkpoints")  # doctest: +SKIP
"""

from caid_algo.experiment.checkpoints import Checkpoints, new_progress
from caid_algo.experiment.record import machine, make_record, result_path, source_commit, summary, write_json
from caid_algo.experiment.run import (
    EVAL_SEED,
    FINAL_MODEL,
    FINAL_SEED,
    TEST_SEED,
    RunHooks,
    execute,
    make_vec,
    random_policy,
    random_run,
    train_run,
)
from caid_algo.experiment.spec import ALGOS, RANDOM, RunSpec, default_metric, env_id_of, task_name

__all__ = [
    "ALGOS", "EVAL_SEED", "FINAL_MODEL", "FINAL_SEED", "RANDOM", "TEST_SEED", "Checkpoints", "RunHooks", "RunSpec",
    "default_metric", "env_id_of", "execute", "machine", "make_record", "make_vec", "new_progress", "random_policy",
    "random_run", "result_path", "source_commit", "summary", "task_name", "train_run", "write_json",
]  # fmt: skip
