"""``caid_algo.sweep`` on a local Ray with 2 CPUs: a two-trial sweep, a rerun that skips it, a killed worker."""

from __future__ import annotations

import json
import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ray = pytest.importorskip("ray", reason='needs Ray Tune: pip install "cmarl[ray]"')
from ray import tune  # noqa: E402

from caid_algo.experiment import RunSpec, execute  # noqa: E402
from caid_algo.sweep import grid, run_sweep  # noqa: E402

TINY = {"batch_size": 4, "buffer_size": 32}
OUTCOME = ("steps", "curve", "final_train", "final_test", "hparams")
SPEC = {"eval_every": 250, "eval_episodes": 2, "final_episodes": 2, "checkpoint_every": 500}


@pytest.fixture(scope="module", autouse=True)
def local_ray() -> Iterator[None]:
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_two_trials_finish_and_a_rerun_skips_them(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    specs = grid(["QMIX"], ["balance"], [0, 1], 1000, hyperparams=TINY, n_envs=1, **SPEC)
    records = run_sweep(specs, tmp_path / "results", tmp_path, verbose=0)
    files = sorted(p.name for p in (tmp_path / "results").iterdir())
    assert files == ["balance__qmix__s0.json", "balance__qmix__s1.json"]
    assert sorted(r["run"] for r in records) == ["balance__qmix__s0", "balance__qmix__s1"]
    before = {f: (tmp_path / "results" / f).read_text() for f in files}
    assert run_sweep(specs, tmp_path / "results", tmp_path, verbose=0) == []
    assert "2 of 2 runs have a result file" in capsys.readouterr().out
    assert {f: (tmp_path / "results" / f).read_text() for f in files} == before


class KillAtFirstCheckpoint(tune.Callback):
    """SIGKILL a trial's worker process at its first checkpoint, once per trial (Tune pauses it there)."""

    def __init__(self) -> None:
        self.pids: dict[str, int] = {}
        self.killed: list[str] = []

    def on_trial_result(self, iteration: int, trials: list[Any], trial: Any, result: dict[str, Any],
                        **info: Any) -> None:  # fmt: skip
        self.pids[trial.trial_id] = result["pid"]

    def on_checkpoint(self, iteration: int, trials: list[Any], trial: Any, checkpoint: Any, **info: Any) -> None:
        if trial.trial_id not in self.killed:
            self.killed.append(trial.trial_id)
            os.kill(self.pids[trial.trial_id], signal.SIGKILL)


def test_a_killed_worker_resumes_from_its_checkpoint(tmp_path: Path) -> None:
    exact = RunSpec("QMIX", "cmarl_envs/Balance-v0", 0, 1500, algo_kwargs=TINY, n_envs=1, **SPEC)
    inexact = RunSpec("QMIX", "cmarl_envs/Balance-v0", 0, 1500, algo_kwargs=TINY, n_envs=2, cell="balance__qmix2",
                      **SPEC)  # fmt: skip
    killer = KillAtFirstCheckpoint()
    records = run_sweep([exact, inexact], tmp_path / "results", tmp_path, callbacks=[killer], max_failures=2,
                        verbose=0)  # fmt: skip
    assert len(killer.killed) == 2
    assert sorted(r["run"] for r in records) == ["balance__qmix2__s0", "balance__qmix__s0"]  # each recorded once
    by_run = {p.stem: json.loads(p.read_text()) for p in (tmp_path / "results").iterdir()}
    assert len(by_run) == 2 and all(r["resumes"] == 1 for r in by_run.values())
    # one env: the resume is exact, the record equals an uninterrupted run's
    whole = execute(exact, None, tmp_path / "whole")
    assert {k: by_run[exact.name][k] for k in OUTCOME} == {k: whole[k] for k in OUTCOME}
    # two envs: the episodes in progress were lost; the run still ends at its budget, its curve whole
    again = by_run[inexact.name]
    assert again["steps"] == 1500 and [c["steps"] for c in again["curve"]][:4] == [2, 250, 500, 750]


def test_a_sweep_with_a_failed_trial_exits_non_zero_naming_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                               capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    from caid_algo import sweep

    checked = sweep.check_buildable

    def let_nope_through(spec: RunSpec, *options: str) -> None:  # as a run that fails only inside its trial
        if spec.env_id != "nope":
            checked(spec, *options)

    monkeypatch.setattr(sweep, "check_buildable", let_nope_through)
    code = sweep.main(["--algos", "qmix", "--envs", "balance", "nope", "--seeds", "0", "-n", "300", "--hyperparams",
                       "n_envs:1", "batch_size:4", "buffer_size:32", "--eval-freq", "250", "--eval-episodes", "1",
                       "--final-episodes", "1", "--max-failures", "0", "-f", str(tmp_path)])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 1, err
    assert "1 of 2 runs failed (no result file in" in err and "['nope__qmix__s0']" in err
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == ["balance__qmix__s0.json"]
