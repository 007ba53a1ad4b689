"""A run's result record: one JSON file per run, the format ``benchmarks/study_report.py`` builds its pages from.

Fields: ``run, cell, task, label, algo, seed, budget, env_id, env_kwargs, algo_kwargs, metric,
group, commit, machine, eval, finished`` (what ran, where and when; ``commit`` is the one that finished
it), then the outcome ``steps, train_seconds, resumes, segments, curve, final_train, final_test, torch,
hparams``. ``segments`` lists each start or resume as ``{"commit", "from_steps", "to_steps",
"train_seconds"}`` (a run that spans sessions can span commits). ``curve`` is a list of
``{"steps", "return_mean", <metric>...}``; ``final_train`` and ``final_test`` are greedy
evaluations on ``"train"`` and ``"test"`` contexts.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from caid_algo.common.files import atomic_write
from caid_algo.experiment.spec import RunSpec

#: the checkout this package lies in (for the commit a run records)
CHECKOUT = Path(__file__).resolve().parents[2]


def source_commit(root: str | os.PathLike[str] = CHECKOUT) -> str:
    """The commit of the code that runs: a snapshot's ``COMMIT`` file, else ``HEAD`` (``+dirty``), else ``unknown``."""
    root = Path(root)
    stamp = root / "COMMIT"
    if stamp.exists():
        return stamp.read_text().strip()
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True)
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "caid_algo", "cmarl_envs", "benchmarks/study.py"],
                               cwd=root, capture_output=True, text=True)  # fmt: skip
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except OSError:
        return "unknown"


def machine() -> str:
    """The machine a run records: architecture and core count."""
    return f"{platform.machine()}, {os.cpu_count()} cores"


def make_record(spec: RunSpec, outcome: dict[str, Any], commit: str, machine_name: str) -> dict[str, Any]:
    """The result record of ``spec`` from its outcome (:func:`caid_algo.experiment.run.train_run`'s return)."""
    return {
        "run": spec.name, "cell": spec.cell, "task": spec.task, "label": spec.label, "algo": spec.algo,
        "seed": spec.seed, "budget": spec.budget, "env_id": spec.env_id, "env_kwargs": spec.env_kwargs,
        "algo_kwargs": spec.algo_kwargs, "metric": spec.metric, "group": spec.group, "commit": commit,
        "machine": machine_name,
        "eval": {"eval_every": spec.eval_every, "eval_episodes": spec.eval_episodes,
                 "final_episodes": spec.final_episodes},
        "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"), **outcome,
    }  # fmt: skip


def result_path(results: str | os.PathLike[str], run: str) -> Path:
    """Where the record of run ``run`` goes under ``results``."""
    return Path(results) / f"{run}.json"


def write_json(path: str | os.PathLike[str], data: dict[str, Any]) -> None:
    """Write ``data`` as JSON atomically (a temporary file beside ``path``, synced, renamed)."""
    text = json.dumps(data, indent=1).encode()
    atomic_write(str(path), lambda f: f.write(text))


def summary(record: dict[str, Any]) -> str:
    """One line: the final returns on train and test contexts, the metric and the training time."""
    metric = record["metric"]
    score = record["final_train"].get(metric, float("nan"))
    return (f"{record['run']}: return {record['final_train']['return_mean']:.2f} (train) "
            f"{record['final_test']['return_mean']:.2f} (test), {metric} {score:.3f}, "
            f"{record['train_seconds'] / 60:.1f} min")  # fmt: skip
