"""Issue 28, the command line as a user types it: ``python -m caid_algo.train``, ``.evaluate`` and ``.sweep``.

Every test drives the real entry points in a subprocess (exit codes, messages, files on disk),
except where only the parsing is checked for every algorithm. A usage error exits 2 with a
message that names the file or the flag, never a traceback, and leaves nothing on disk.
"""

from __future__ import annotations

import json
import os
import shlex
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from caid_algo import QMIX
from caid_algo.experiment.cli import check_buildable, hyperparam_names
from caid_algo.experiment.spec import ALGOS

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
TINY = ["--eval-freq", "250", "--eval-episodes", "1", "--final-episodes", "1"]
TINY_HP = ["n_envs:1", "batch_size:4", "buffer_size:32"]


def entry_point(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", f"caid_algo.{module}", *args]


def run_all(commands: list[list[str]], cwd: Path, timeout: float = 300) -> list[subprocess.CompletedProcess[str]]:
    """Run the commands side by side (each mostly imports), and wait for all of them."""
    procs = [subprocess.Popen(c, cwd=cwd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for c in commands]  # fmt: skip
    done = []
    for cmd, proc in zip(commands, procs):
        out, err = proc.communicate(timeout=timeout)
        done.append(subprocess.CompletedProcess(cmd, proc.returncode, out, err))
    return done


def test_a_run_shorter_than_save_freq_writes_its_final_model_and_result(tmp_path: Path) -> None:
    # the command (lower-case algorithm, as RL Zoo users type it), below the default --save-freq of 50,000
    logs = tmp_path / "deep" / "logs"  # folders that do not exist yet
    train = entry_point("train", "--algo", "qmix", "--env", "cmarl_envs/Balance-v0", "-n", "300", "--seed", "0",
                        "--log-folder", str(logs), "--hyperparams", *TINY_HP, *TINY)  # fmt: skip
    [trained] = run_all([train], tmp_path)
    assert trained.returncode == 0, trained.stderr
    run = logs / "balance__qmix__s0"
    record = json.loads((logs / "results" / f"{run.name}.json").read_text())
    assert record["steps"] >= 300 and record["algo"] == "QMIX"
    assert QMIX.load(str(run / "final.zip")).num_timesteps == record["steps"]
    assert sorted(p.name for p in run.iterdir()) == ["final.zip"]  # no checkpoint was due, no temporary file left
    assert not list(logs.rglob("*.tmp"))
    evaluate = entry_point("evaluate", "--algo", "qmix", "--env", "balance", "--model", str(run / "final.zip"),
                           "--episodes", "1", "--n-envs", "1")  # fmt: skip
    bad_env = entry_point("evaluate", "--algo", "Qmix", "--env", "balance", "--model", str(run / "final.zip"),
                          "--env-kwargs", "bogus:1")  # fmt: skip
    evaluated, refused = run_all([evaluate, bad_env], tmp_path)
    assert evaluated.returncode == 0, evaluated.stderr
    assert json.loads(evaluated.stdout) == {"train": record["final_train"], "test": record["final_test"]}
    assert refused.returncode == 2 and "--env-kwargs" in refused.stderr and "Traceback" not in refused.stderr


@pytest.mark.parametrize("algo", ALGOS)
def test_hyperparams_take_every_argument_the_constructor_takes(algo: str) -> None:
    from caid_algo.train import build_parser, spec_from_args

    names = hyperparam_names(algo)
    base = {"learning_rate": "0.0005", "gamma": "0.9", "batch_size": "4", "buffer_size": "32"}
    given = {k: v for k, v in base.items() if k in names}
    args = build_parser().parse_args(["--algo", algo.lower(), "--env", "balance", "--hyperparams",
                                      *(f"{k}:{v}" for k, v in given.items())])  # fmt: skip
    spec = spec_from_args(args)
    assert spec.algo == algo and spec.algo_kwargs == {k: json.loads(v) for k, v in given.items()}


def test_the_help_example_and_caid_with_base_hyperparameters_build() -> None:
    from caid_algo.train import build_parser, spec_from_args

    parser = build_parser()
    for argv in (
        [
            "--algo",
            "QMIX",
            "--env",
            "balance",
            "--env-kwargs",
            "permute_agents:True",
            "--hyperparams",
            "learning_rate:0.0005",
            "n_envs:1",
            "--eval-freq",
            "20000",
            "--save-freq",
            "50000",
        ],
        [
            "--algo",
            "CAID",
            "--env",
            "balance",
            "--hyperparams",
            "batch_size:4",
            "buffer_size:32",
            "learning_rate:0.0005",
            "mixer:vdn",
            'policy_kwargs:{"caid_d_model":8,"caid_n_heads":2}',
        ],
    ):
        spec = spec_from_args(parser.parse_args(argv))
        check_buildable(spec)  # the model takes them
    assert spec.algo_kwargs["batch_size"] == 4 and spec.algo_kwargs["mixer"] == "vdn"


def test_the_sweep_takes_every_constructor_argument_too() -> None:
    from caid_algo.sweep import build_parser, specs_from_args

    args = build_parser().parse_args(["--algos", "caid", "--envs", "balance", "--seeds", "0", "1", "-n", "100",
                                      "--hyperparams", "batch_size:4", "buffer_size:32", "--grid",
                                      "learning_rate:[0.001,0.0005]", "contextual_state:[true,false]"])  # fmt: skip
    specs = specs_from_args(args)
    assert len(specs) == 8 and {s.algo for s in specs} == {"CAID"}
    assert {(s.algo_kwargs["learning_rate"], s.algo_kwargs["contextual_state"]) for s in specs} == {
        (0.001, True),
        (0.001, False),
        (0.0005, True),
        (0.0005, False),
    }
    assert all(s.algo_kwargs["batch_size"] == 4 for s in specs)


def _conf_files(folder: Path) -> dict[str, Path]:
    files = {"bad.yml": "a: [1\n", "bad.json": '{"a": 1,}', "env_kwargs.yml": "env_kwargs: 5\n",
             "unknown.json": '{"learnin_rate": 0.1}', "binary.json": b"\xff\xfe\x00"}  # fmt: skip
    out = {}
    for name, text in files.items():
        out[name] = folder / name
        if isinstance(text, bytes):
            out[name].write_bytes(text)
        else:
            out[name].write_text(text)
    (folder / "afile").write_text("x")
    return out


#: the issue's cases, each run as a user runs it (a subprocess); the others below run in-process (faster)
TRAIN_USAGE = [
    (["-conf", "bad.yml"], "--conf-file 'bad.yml' is not valid YAML"),
    (["-conf", "bad.json"], "--conf-file 'bad.json' is not valid JSON"),
    (["--hyperparams", "env_kwargs:5"], "--hyperparams: env_kwargs must be a mapping of env argument names"),
    (["--seed", str(2**70)], "argument --seed: must be an integer in [0, 4294967295]"),
    (["--device", "bogus"], "--device must be 'auto', 'cpu', 'cuda' or 'cuda:<index>', got 'bogus'"),
    (["-f", "afile/logs"], "-f/--log-folder 'afile/logs' lies under the file"),
]  # fmt: skip
TRAIN_USAGE_IN_PROCESS = [
    (["-conf", "binary.json"], "--conf-file 'binary.json' cannot be read"),
    (["-conf", "env_kwargs.yml"], "--conf-file 'env_kwargs.yml': env_kwargs must be a mapping"),
    (["-conf", "unknown.json"], "--conf-file 'unknown.json': unknown hyperparameter(s) ['learnin_rate']"),
    (["--seed", "2**70"], "argument --seed: must be an integer"),
    (["-f", "afile"], "-f/--log-folder 'afile' is a file, not a folder"),
    (["--results", "afile/results"], "--results 'afile/results' lies under the file"),
    (["-tb", "afile"], "-tb/--tensorboard-log 'afile' is a file"),
    (["--algo", "ppo"], "argument --algo: invalid choice: 'ppo'"),
]  # fmt: skip
if not torch.cuda.is_available():
    TRAIN_USAGE_IN_PROCESS.append((["--device", "cuda"], "--device='cuda', but this machine has no CUDA device"))
TRAIN_BASE = ["--algo", "QMIX", "--env", "balance", "-n", "100", "-f", "logs"]


def test_train_usage_errors_name_the_file_or_flag(tmp_path: Path) -> None:
    _conf_files(tmp_path)
    results = run_all([entry_point("train", *TRAIN_BASE, *args) for args, _ in TRAIN_USAGE], tmp_path)
    for (args, named), done in zip(TRAIN_USAGE, results):
        assert done.returncode == 2, (args, done.stderr)
        assert named in done.stderr, (args, done.stderr)
        assert "Traceback" not in done.stderr, args
    assert not (tmp_path / "logs").exists()  # nothing was started


@pytest.mark.parametrize(
    ("args", "named"), TRAIN_USAGE_IN_PROCESS, ids=[" ".join(a) for a, _ in TRAIN_USAGE_IN_PROCESS]
)
def test_more_train_usage_errors(args: list[str], named: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                 capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    from caid_algo.train import main

    _conf_files(tmp_path)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main([*TRAIN_BASE, *args])
    assert exit_info.value.code == 2 and named in capsys.readouterr().err
    assert not (tmp_path / "logs").exists()


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # free once the socket closes: nothing listens there


SWEEP_BASE = ["--algos", "qmix", "--envs", "balance", "-n", "100", "-f", "sweeps", "--hyperparams", *TINY_HP]
SWEEP_USAGE = [
    (["--envs", "nope"], "run nope__qmix: --envs / --env-kwargs / --env-grid ('nope', {}): NameNotFound"),
    (["--grid", "learning_rate:[-1]"], "run balance__qmix__learning_rate=-1: --hyperparams / --grid: "
                                       "learning_rate must be > 0, got -1"),
    (["--env-kwargs", "bogus:1"], "run balance__qmix: --envs / --env-kwargs / --env-grid"),
    (["--cpus-per-trial", "-1"], "argument --cpus-per-trial: must be a number > 0, got '-1'"),
    (["--address", f"127.0.0.1:{_closed_port()}"], "--address: no Ray cluster answers at '127.0.0.1:"),
]  # fmt: skip
SWEEP_USAGE_IN_PROCESS = [
    (["--hyperparams", "env_kwargs:5"], "--hyperparams: env_kwargs must be a mapping"),
    (["--grid", "learning_rate:0.1"], "--grid/--env-grid: grid 'learning_rate' must be a non-empty list"),
    (["--env-grid", "context_distribution:[test]"], "context_distribution is set by the run"),
    (["--seeds", "0", "0"], "two runs share a name: ['balance__qmix__s0']"),
    (["--seeds", str(2**70)], "argument --seeds: must be an integer in [0, 4294967295]"),
    (["--gpus-per-trial", "nan"], "argument --gpus-per-trial: must be a finite number"),
    (["--max-failures", "-2"], "argument --max-failures: must be an integer >= 0, or -1"),
    (["--address", "nowhere"], "--address: 'nowhere' is not a Ray address"),
    (["-f", "afile"], "-f/--log-folder 'afile' is a file, not a folder"),
    (["--algos", "ppo"], "argument --algos: invalid choice: 'ppo'"),
]  # fmt: skip


def test_sweep_refuses_bad_runs_before_ray_starts(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason='needs Ray Tune: pip install "cmarl[ray]"')
    results = run_all([entry_point("sweep", *SWEEP_BASE, *args) for args, _ in SWEEP_USAGE], tmp_path)
    for (args, named), done in zip(SWEEP_USAGE, results):
        assert done.returncode == 2, (args, done.stderr[-2000:])
        assert named in done.stderr, (args, done.stderr[-2000:])
        assert "Traceback" not in done.stderr and "Started a local Ray instance" not in done.stderr, args
    assert not (tmp_path / "sweeps").exists()  # Tune's storage was never made


@pytest.mark.parametrize(
    ("args", "named"), SWEEP_USAGE_IN_PROCESS, ids=[" ".join(a) for a, _ in SWEEP_USAGE_IN_PROCESS]
)
def test_more_sweep_usage_errors(args: list[str], named: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                 capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    pytest.importorskip("ray", reason='needs Ray Tune: pip install "cmarl[ray]"')
    import ray

    from caid_algo.sweep import main

    (tmp_path / "afile").write_text("x")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main([*SWEEP_BASE, *args])
    assert exit_info.value.code == 2 and named in capsys.readouterr().err
    assert not (tmp_path / "sweeps").exists() and not ray.is_initialized()


# ---------------------------------------------------------------------- the documented commands, as written
def documented_commands() -> list[tuple[str, str, list[str]]]:
    """``(where, module, argv)`` of every complete ``python -m caid_algo.<cli>`` line in the README, the docs and
    the ``--help`` texts (continuation lines joined, comments and ``VAR=value`` prefixes dropped, ``...`` skipped)."""
    import caid_algo.evaluate
    import caid_algo.sweep
    import caid_algo.train

    sources = {"README.md": (ROOT / "README.md").read_text(), "docs/cluster.md": (ROOT / "docs/cluster.md").read_text()}
    sources.update({f"--help of {m.__name__}": m.__doc__ or "" for m in (caid_algo.train, caid_algo.sweep,
                                                                           caid_algo.evaluate)})  # fmt: skip
    out = []
    for where, text in sources.items():
        lines = iter(text.splitlines())
        for line in lines:
            while line.rstrip().endswith("\\"):
                line = line.rstrip()[:-1] + " " + next(lines).strip()
            line = line.split("#", 1)[0].strip()
            words = shlex.split(line) if "python -m caid_algo." in line and "`" not in line else []
            while words and "=" in words[0]:
                words.pop(0)  # RAY_ADDRESS=...
            if words[:2] == ["python", "-m"] and "..." not in words and "--help" not in words:
                out.append((where, words[2].split(".", 1)[1], words[3:]))
    return out


def test_the_documented_commands_parse_and_build(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import caid_algo.evaluate
    import caid_algo.sweep
    import caid_algo.train

    commands = documented_commands()
    assert {m for _, m, _ in commands} == {"train", "sweep", "evaluate"} and len(commands) >= 8
    monkeypatch.chdir(tmp_path)
    (tmp_path / "hyperparams").mkdir()
    (tmp_path / "hyperparams" / "qmix.yml").write_text("cmarl_envs/Balance-v0:\n  n_timesteps: !!float 2e5\n"
                                                      "  learning_rate: 0.0005\n  n_envs: 4\n")  # fmt: skip
    for where, module, argv in commands:
        if module == "train":
            spec = caid_algo.train.spec_from_args(caid_algo.train.build_parser().parse_args(argv))
            check_buildable(spec)
        elif module == "sweep":
            assert caid_algo.sweep.specs_from_args(caid_algo.sweep.build_parser().parse_args(argv)), where
        else:
            caid_algo.evaluate.build_parser().parse_args(argv)
