"""``caid_algo.experiment`` and ``python -m caid_algo.train``/``evaluate``: train, interrupt, resume, evaluate."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from caid_algo import QMIX
from caid_algo.experiment import Checkpoints, RunHooks, RunSpec, execute
from caid_algo.train import main as train_main

ROOT = Path(__file__).resolve().parents[2]
TINY = {"batch_size": 4, "buffer_size": 32}
OUTCOME = ("steps", "curve", "final_train", "final_test", "hparams")
CLI = ["--algo", "QMIX", "--env", "balance", "--hyperparams", "n_envs:1", "batch_size:4", "buffer_size:32",
       "--eval-freq", "250", "--eval-episodes", "2", "--final-episodes", "2", "--save-freq", "500"]  # fmt: skip


def tiny_spec(budget: int = 1500, n_envs: int = 1) -> RunSpec:
    return RunSpec("QMIX", "cmarl_envs/Balance-v0", 0, budget, algo_kwargs=TINY, n_envs=n_envs, eval_every=250,
                   eval_episodes=2, final_episodes=2, checkpoint_every=500)  # fmt: skip


def same_parameters(a: str | Path, b: str | Path) -> bool:
    sa, sb = QMIX.load(str(a)).online.state_dict(), QMIX.load(str(b)).online.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


class StopAtFirstCheckpoint(RunHooks):
    def on_checkpoint(self, folder: Path, steps: int) -> None:
        raise KeyboardInterrupt


def test_a_checkpoint_with_the_old_buffer_name_still_resumes(tmp_path: Path) -> None:
    """Checkpoints written before the buffer file was named for its format hold replay_buffer.pkl."""
    spec = tiny_spec()
    whole = execute(spec, tmp_path / "results_a", tmp_path / "a")
    with pytest.raises(KeyboardInterrupt):
        execute(spec, tmp_path / "results_b", tmp_path / "b", hooks=StopAtFirstCheckpoint())
    newest = Checkpoints(tmp_path / "b" / spec.name).newest()
    (newest / "replay_buffer.zip").rename(newest / "replay_buffer.pkl")
    resumed = execute(spec, tmp_path / "results_b", tmp_path / "b")
    assert resumed["resumes"] == 1, "resumed from the old checkpoint, not started over"
    assert {k: resumed[k] for k in OUTCOME} == {k: whole[k] for k in OUTCOME}


def test_resume_after_an_interruption_equals_the_uninterrupted_run(tmp_path: Path) -> None:
    spec = tiny_spec()
    whole = execute(spec, tmp_path / "results_a", tmp_path / "a")
    with pytest.raises(KeyboardInterrupt):
        execute(spec, tmp_path / "results_b", tmp_path / "b", hooks=StopAtFirstCheckpoint())
    assert not (tmp_path / "results_b").exists()
    newest = Checkpoints(tmp_path / "b" / spec.name).newest()
    assert newest is not None and {p.name for p in newest.iterdir()} == {"model.zip", "replay_buffer.zip",
                                                                         "progress.json"}  # fmt: skip
    resumed = execute(spec, tmp_path / "results_b", tmp_path / "b")
    assert resumed["resumes"] == 1 and whole["resumes"] == 0
    assert {k: resumed[k] for k in OUTCOME} == {k: whole[k] for k in OUTCOME}
    assert same_parameters(tmp_path / "a" / spec.name / "final.zip", tmp_path / "b" / spec.name / "final.zip")
    on_disk = json.loads((tmp_path / "results_b" / f"{spec.name}.json").read_text())
    assert on_disk == resumed
    assert set(on_disk) == {
        "run",
        "cell",
        "task",
        "label",
        "algo",
        "seed",
        "budget",
        "env_id",
        "env_kwargs",
        "algo_kwargs",
        "metric",
        "group",
        "commit",
        "machine",
        "eval",
        "finished",
        "steps",
        "train_seconds",
        "resumes",
        "segments",
        "curve",
        "final_train",
        "final_test",
        "torch",
        "hparams",
    }
    assert on_disk["run"] == "balance__qmix__s0" and on_disk["metric"] == "success_mean"


def test_the_record_lists_each_segment_with_its_commit(tmp_path: Path) -> None:
    """A run resumed under another commit says which commit trained which steps."""
    spec = tiny_spec()
    with pytest.raises(KeyboardInterrupt):
        execute(spec, None, tmp_path / "a", commit="first", hooks=StopAtFirstCheckpoint())
    saved = json.loads((Checkpoints(tmp_path / "a" / spec.name).newest() / "progress.json").read_text())["steps"]
    assert saved >= 500  # the first checkpoint step (or the episode boundary after it, with one env)
    resumed = execute(spec, None, tmp_path / "a", commit="second")
    steps = [(s["commit"], s["from_steps"], s["to_steps"]) for s in resumed["segments"]]
    assert steps == [("first", 0, saved), ("second", saved, resumed["steps"])] and resumed["commit"] == "second"
    assert all(s["train_seconds"] > 0 for s in resumed["segments"])
    whole = execute(spec, None, tmp_path / "whole", commit="first")
    assert [(s["commit"], s["from_steps"], s["to_steps"]) for s in whole["segments"]] == [("first", 0, whole["steps"])]


def test_a_checkpoint_without_segments_resumes_with_an_unrecorded_first_segment(tmp_path: Path) -> None:
    """Checkpoints written before segments were recorded: the steps before the resume keep commit None."""
    spec = tiny_spec()
    with pytest.raises(KeyboardInterrupt):
        execute(spec, None, tmp_path, commit="old", hooks=StopAtFirstCheckpoint())
    progress_file = Checkpoints(tmp_path / spec.name).newest() / "progress.json"
    progress = json.loads(progress_file.read_text())
    del progress["segments"]
    progress_file.write_text(json.dumps(progress))
    resumed = execute(spec, None, tmp_path, commit="new")
    first, second = resumed["segments"]
    assert (first["commit"], first["from_steps"], first["to_steps"]) == (None, 0, progress["steps"])
    assert first["train_seconds"] == progress["train_seconds"]
    assert (second["commit"], second["from_steps"], second["to_steps"]) == ("new", progress["steps"], resumed["steps"])


def test_a_checkpoint_resumes_only_under_the_settings_it_was_trained_with(tmp_path: Path) -> None:
    """Another seed, env or hyperparameter under the same run name is refused, and the checkpoint kept."""
    spec = tiny_spec()
    with pytest.raises(KeyboardInterrupt):
        execute(spec, None, tmp_path, hooks=StopAtFirstCheckpoint())
    newest = Checkpoints(tmp_path / spec.name).newest()
    other = RunSpec(**{**spec.__dict__, "algo_kwargs": {**TINY, "lr": 1e-4}})
    with pytest.raises(ValueError, match=r"algo_kwargs=.*'lr': 0.0001.*another cell name"):
        execute(other, None, tmp_path)
    assert Checkpoints(tmp_path / spec.name).newest() == newest, "the refused checkpoint is not deleted"
    progress_file = newest / "progress.json"  # a checkpoint of before the settings were recorded resumes
    progress = json.loads(progress_file.read_text())
    assert progress["trained_with"]["algo_kwargs"] == TINY and progress["trained_with"]["n_envs"] == 1
    del progress["trained_with"]
    progress_file.write_text(json.dumps(progress))
    assert execute(spec, None, tmp_path)["resumes"] == 1


def test_a_longer_budget_resumes_from_the_checkpoint_at_the_end(tmp_path: Path) -> None:
    first = execute(tiny_spec(1000, n_envs=2), None, tmp_path)
    assert first["steps"] == 1000 and Checkpoints(tmp_path / "balance__qmix__s0").newest().name == "step-000001000"
    longer = execute(tiny_spec(1500, n_envs=2), None, tmp_path)
    assert longer["resumes"] == 1 and longer["steps"] == 1500
    assert longer["curve"][: len(first["curve"]) - 1] == first["curve"][:-1]  # the curve so far is kept
    # one point per step, ending at the budget (1500 is also an evaluation step of eval_every=250)
    assert [c["steps"] for c in longer["curve"]][-3:] == [1000, 1250, 1500]
    assert [c["steps"] for c in first["curve"]][-2:] == [750, 1000]


def _wait_for_checkpoint(proc: subprocess.Popen[str], run_folder: Path, deadline_s: float = 240.0) -> None:
    deadline = time.monotonic() + deadline_s
    while Checkpoints(run_folder).newest() is None:
        assert proc.poll() is None, "the run ended before its first checkpoint"
        assert time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.05)


def test_cli_train_interrupt_resume_evaluate(tmp_path: Path) -> None:
    logs, run = tmp_path / "logs", "balance__qmix__s0"
    cmd = [sys.executable, "-m", "caid_algo.train", *CLI, "-n", "3000", "-f", str(logs)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_checkpoint(proc, logs / run)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 130, err
    assert "--resume" in err and str(logs / run) in out
    assert not (logs / "results" / f"{run}.json").exists()
    again = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
    assert again.returncode == 2 and "--resume" in again.stderr  # checkpoints are not overwritten silently
    resumed = subprocess.run([*cmd, "--resume"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming at" in resumed.stdout and f"result: {logs / 'results' / run}.json" in resumed.stdout
    record = json.loads((logs / "results" / f"{run}.json").read_text())
    assert record["resumes"] == 1 and record["steps"] >= 3000
    whole = execute(tiny_spec(3000), None, tmp_path / "whole")
    assert {k: record[k] for k in OUTCOME} == {k: whole[k] for k in OUTCOME}
    evaluated = subprocess.run(
        [sys.executable, "-m", "caid_algo.evaluate", "--algo", "QMIX", "--env", "balance", "--model",
         str(logs / run / "final.zip"), "--episodes", "2", "--n-envs", "1"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert evaluated.returncode == 0, evaluated.stderr
    scores = json.loads(evaluated.stdout)
    assert scores == {"train": record["final_train"], "test": record["final_test"]}
    done = subprocess.run([*cmd, "--resume"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0 and "finished already" in done.stdout


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["-n", "-5"], "-n/--n-timesteps"),
        (["-n", "1.5"], "-n/--n-timesteps"),
        (["--seed", "-1"], "--seed"),
        (["--hyperparams", "learnin_rate:0.1"], "learnin_rate"),
        (["--hyperparams", "batch_size:0"], "batch_size"),
        (["--hyperparams", "n_envs:0"], "n_envs"),
        (["--hyperparams", "batch_size"], "--hyperparams"),
        (["--env-kwargs", "max_cycles"], "--env-kwargs"),
        (["--env-kwargs", "no_such_feature:1"], "--env-kwargs"),
        (["--env-kwargs", "context_distribution:test"], "context_distribution"),
        (["--eval-freq", "0"], "--eval-freq"),
        (["-conf", "/no/such/file.yml"], "--conf-file"),
    ],
)
def test_bad_arguments_name_themselves(args: list[str], named: str, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    with pytest.raises(SystemExit) as exit_info:
        train_main(["--algo", "QMIX", "--env", "balance", "-f", str(tmp_path), *args])
    assert exit_info.value.code == 2
    assert named in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing was started


@pytest.mark.parametrize(("argv", "named"), [(["--algo", "PPO"], "--algo"), (["--env", "nosuch/Env-v0"], "--env")])
def test_unknown_algorithm_or_env_is_named(argv: list[str], named: str, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    base = {"--algo": "QMIX", "--env": "balance"}
    base.update(dict(zip(argv[::2], argv[1::2])))
    with pytest.raises(SystemExit):
        train_main([x for kv in base.items() for x in kv] + ["-f", str(tmp_path)])
    assert named in capsys.readouterr().err


def test_conf_file_in_rl_zoo_layout(tmp_path: Path) -> None:
    from caid_algo.train import build_parser, spec_from_args

    conf = tmp_path / "qmix.json"
    conf.write_text(json.dumps({"cmarl_envs/Balance-v0": {"n_timesteps": 4000, "n_envs": 2, "learning_rate": 0.001,
                                                          "env_kwargs": {"permute_agents": False}}}))  # fmt: skip
    args = build_parser().parse_args(["--algo", "QMIX", "--env", "balance", "-conf", str(conf),
                                      "--hyperparams", "learning_rate:0.0005"])  # fmt: skip
    spec = spec_from_args(args)
    assert (spec.budget, spec.n_envs, spec.algo_kwargs, spec.env_kwargs) == (
        4000,
        2,
        {"learning_rate": 0.0005},
        {"permute_agents": False},
    )


def test_run_spec_checks_its_fields() -> None:
    with pytest.raises(ValueError, match="algo must be one of"):
        RunSpec("PPO", "cmarl_envs/Balance-v0", 0, 10)
    with pytest.raises(ValueError, match="budget must be an integer >= 0, got -1"):
        RunSpec("QMIX", "cmarl_envs/Balance-v0", 0, -1)
    with pytest.raises(ValueError, match="n_envs"):
        RunSpec("QMIX", "cmarl_envs/Balance-v0", 0, 10, algo_kwargs={"n_envs": 2})
    with pytest.raises(ValueError, match="unknown key"):
        RunSpec.from_dict({**tiny_spec().to_dict(), "budgett": 3})
    spec = RunSpec("QMIX", "cmarl_envs/Protoss5Vs5-v0", 3, 10)
    assert (spec.name, spec.task, spec.metric) == ("protoss_5_vs_5__qmix__s3", "protoss_5_vs_5", "battle_won_mean")
    assert RunSpec.from_dict(spec.to_dict()) == spec


def test_sweep_without_ray_says_how_to_install(monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    from caid_algo import sweep

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now fails, as where it is not installed
    with pytest.raises(SystemExit) as exit_info:
        sweep.main(["--algos", "QMIX", "--envs", "balance", "-n", "100"])
    assert exit_info.value.code == 2
    assert 'pip install "cmarl[ray]"' in capsys.readouterr().err


def test_an_interrupt_swallowed_by_a_c_callback_is_raised_again_at_the_next_hook() -> None:
    # cffi drops an exception raised in Python code it calls back (pymunk's space finaliser): the watch keeps it
    from caid_algo.experiment.run import InterruptWatch

    before = signal.getsignal(signal.SIGINT)
    with InterruptWatch() as watch:
        watch.check()  # nothing yet
        try:
            os.kill(os.getpid(), signal.SIGINT)  # the handler runs as soon as os.kill returns
        except KeyboardInterrupt:
            pass  # what cffi does with it
        with pytest.raises(KeyboardInterrupt):
            watch.check()
    assert signal.getsignal(signal.SIGINT) is before
