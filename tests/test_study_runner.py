"""``benchmarks/study.py run``: a SIGTERM to the runner ends its workers; a worker that dies ends the runner.

Neither leaves a process training on its own: an orphaned worker beside a restarted runner, or a runner
waiting forever for a dead worker's result (as ``multiprocessing.Pool`` does).
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def children(pid: int) -> set[int]:
    """The live child processes of ``pid`` (Linux: /proc/<pid>/task/<tid>/children)."""
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out |= {int(c) for c in (task / "children").read_text().split()}
        except FileNotFoundError:
            continue
    return out


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has ended


def wait_for(condition, what: str, limit: float = 120.0):
    # a generous ceiling for a slow machine; the test asserts an outcome, not how fast it comes
    deadline = time.monotonic() + limit
    while not condition():
        assert time.monotonic() < deadline, f"gave up waiting for {what}"
        time.sleep(0.2)


def start_runner(tmp_path):
    cmd = [sys.executable, str(ROOT / "benchmarks" / "study.py"), "run", "--cells", "pilot__qmix", "--seeds", "0",
           "--jobs", "1", "--budget", "100000", "--checkpoint-every", "2000", "--eval-every", "100000",
           "--results", str(tmp_path / "results"), "--checkpoints", str(tmp_path / "checkpoints")]  # fmt: skip
    # its output (and its workers') to a file: a pipe nobody reads while it runs could fill and stall it
    with open(tmp_path / "runner.log", "w") as log:
        runner = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    # the pool's worker is training once it wrote its first checkpoint
    wait_for(lambda: (tmp_path / "checkpoints" / "pilot__qmix__s0").exists() or runner.poll() is not None,
             "the first checkpoint")  # fmt: skip
    assert runner.poll() is None, (tmp_path / "runner.log").read_text()
    return runner, children(runner.pid)  # the worker (and multiprocessing's resource tracker, if any)


def stop(runner, workers):
    for pid in [runner.pid, *workers]:
        if alive(pid):
            os.kill(pid, signal.SIGKILL)
    runner.wait()


def training_workers(runner_pid: int) -> set[int]:
    return {p for p in children(runner_pid) if "spawn_main" in Path(f"/proc/{p}/cmdline").read_text()}


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads /proc")
def test_sigterm_to_the_runner_ends_its_workers(tmp_path):
    runner, workers = start_runner(tmp_path)
    try:
        assert workers
        os.kill(runner.pid, signal.SIGTERM)
        assert runner.wait(timeout=120) == 128 + signal.SIGTERM
        wait_for(lambda: not any(alive(w) for w in workers), "the workers to end")
    finally:
        stop(runner, workers)
    assert not (tmp_path / "results" / "pilot__qmix__s0.json").exists()


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads /proc")
def test_a_worker_that_dies_ends_the_runner_with_the_runs_named(tmp_path):
    runner, workers = start_runner(tmp_path)
    try:
        (worker,) = training_workers(runner.pid)
        os.kill(worker, signal.SIGKILL)  # as the OOM killer would
        assert runner.wait(timeout=120) == 1
        out = (tmp_path / "runner.log").read_text()
        assert "a worker process died" in out and "1 run(s) not finished: pilot__qmix__s0" in out
        wait_for(lambda: not any(alive(w) for w in workers), "the workers to end")
    finally:
        stop(runner, workers)
