"""The reproduction study (issue 10): CAID against QMIX at the paper's budget, with controls and calibration.

Each *cell* is one algorithm setting on one task (see ``CELLS``); a *run* is a cell and a
seed. A run trains with the Table 2 defaults for its budget of env steps on ``"train"``
contexts, takes a greedy evaluation curve on ``"train"`` contexts every ``--eval-every``
steps, and ends with ``--final-episodes`` greedy episodes on ``"train"`` and as many on
``"test"`` contexts (never sampled in training).

Runs survive interruption. Every ``--checkpoint-every`` steps a run writes its model, its
replay buffer and its curve so far into a new folder under the checkpoint root (default
``~/.cache/cmarl/study/<run>/step-N``; the folder is renamed into place only when complete,
so a kill leaves the previous one whole), and a restarted run resumes from the newest. A
resumed run reseeds its env resets (the eight envs' episodes in progress are lost, as a
mid-episode save always does). A finished run writes ``benchmarks/results/study/<run>.json``
(the curve, the final evaluations, the commit, the budget, the seed, the settings and the
training wall time) and its final model beside its checkpoints; runs with a result file are
skipped.

The run itself (training, checkpoints, resume, evaluations, the record) is
``caid_algo.experiment``, the same code as ``python -m caid_algo.train`` and every
``python -m caid_algo.sweep`` trial; this file holds the study's cells and its process pool.

``--snapshot`` runs the code of the checkout's ``HEAD`` from a copy under the checkpoint
root, so that edits made to the work tree while the study runs do not leak into it; each
result file records the commit it ran.

On a shared machine run it at low priority (``nice -n 19``). Where the kernel schedules by
session (autogroup: ``/proc/sys/kernel/sched_autogroup_enabled`` is 1, as on most Linux
distributions), ``nice`` only ranks processes within their own session, so a study started
with ``setsid`` or from its own terminal still takes a fair share of the cores from every other
session; ``echo 19 > /proc/self/autogroup`` in that session's shell lowers the whole session.

    python benchmarks/study.py run --group pilot --seeds 0 1 --jobs 2 --snapshot
    python benchmarks/study.py run --group physics --seeds 0 1 2 --jobs 2 --snapshot
    python benchmarks/study.py run --group baselines --seeds 0 1 2 --jobs 2 --snapshot   # issue 13
    # Table 1 (issue 25): whole hours in every evaluation (80 episodes = 10 slices on each of the 8 envs)
    python benchmarks/study.py run --group table1_pilot --seeds 0 --eval-every 20000 --eval-episodes 8 \
        --final-episodes 8 --checkpoint-every 5000 --snapshot
    python benchmarks/study.py run --cells jinan_3x4__caid jinan_3x4__qmix --seeds 0 1 2 --eval-every 100000 \
        --eval-episodes 80 --final-episodes 80 --snapshot
    python benchmarks/study.py status
    python benchmarks/study.py report        # docs/results.md and its plots (benchmarks/study_report.py)
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import signal
import subprocess
import sys
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the code beside this file (a snapshot's), before any installed copy

from caid_algo.experiment import RANDOM, Checkpoints, RunSpec, execute, machine, source_commit, summary  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "study"
CHECKPOINTS = Path(os.environ.get("CMARL_STUDY_CACHE", Path.home() / ".cache" / "cmarl" / "study"))


@dataclass(frozen=True)
class Cell:
    """One algorithm setting on one task.

    :param task: short task name (the report's rows).
    :param env_id: Gymnasium id.
    :param algo: ``caid_algo`` class name, or ``"random"`` (uniform allowed actions, no training).
    :param label: the cell's name in the report (``CAID``, ``CAID(identities="index")``, ...).
    :param steps: budget in env steps.
    :param algo_kwargs: constructor arguments beyond Table 2.
    :param env_kwargs: env arguments (``context_distribution`` is set by the runner).
    :param metric: the episode statistic shown beside the return (success or win rate).
    :param group: ``pilot``, ``physics``, ``skirmish``, ``baselines`` (issue 13: every algorithm on balance) or
        ``diagnostics`` (one-seed runs that test an explanation of a result; kept out of the across-task table).
    """

    task: str
    env_id: str
    algo: str
    label: str
    steps: int
    algo_kwargs: dict[str, Any] = field(default_factory=dict)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    metric: str = "success_mean"
    group: str = "physics"


def _cells() -> dict[str, Cell]:
    m = 1_000_000
    balance, passage = "cmarl_envs/Balance-v0", "cmarl_envs/Passage-v0"
    cells = {
        # physics at the paper's VMAS budget; permute_agents=True is the envs' default, stated for the record
        "balance__qmix": Cell("balance", balance, "QMIX", "QMIX", m, env_kwargs={"permute_agents": True}),
        "balance__caid": Cell("balance", balance, "CAID", "CAID", m, env_kwargs={"permute_agents": True}),
        "balance__caid_index": Cell("balance", balance, "CAID", 'CAID(identities="index")', m,
                                    {"identities": "index"}, {"permute_agents": True}),
        "balance__caid_none": Cell("balance", balance, "CAID", 'CAID(identities="none")', m,
                                   {"identities": "none"}, {"permute_agents": True}),
        "balance__random": Cell("balance", balance, RANDOM, "random", 0, env_kwargs={"permute_agents": True}),
        "passage__qmix": Cell("passage", passage, "QMIX", "QMIX", m, env_kwargs={"permute_agents": True}),
        "passage__caid": Cell("passage", passage, "CAID", "CAID", m, env_kwargs={"permute_agents": True}),
        "passage__random": Cell("passage", passage, RANDOM, "random", 0, env_kwargs={"permute_agents": True}),
        # Table 2 counts updates and target copies in episodes: in 1M steps passage's 500-step episodes gave
        # QMIX 233 updates and 9 copies, balance's ~100-step ones 1,254-1,262 and 50 (read from the final
        # models); this cell gives passage balance's schedule (seed 0: 936 updates, 49 copies)
        "passage__qmix_balance_schedule": Cell(
            "passage", passage, "QMIX", "QMIX(target_update_interval=40, train_every_episodes=2)", m,
            {"target_update_interval": 40, "train_every_episodes": 2}, {"permute_agents": True}, group="diagnostics"),
        # the pilot: what the paper leaves open (the regulator's start, the target pass's identities)
        "pilot__caid_default": Cell("balance", balance, "CAID", 'CAID(regulator_init="default")', 200_000,
                                    {"regulator_init": "default", "target_identities": "sampled"}, group="pilot"),
        "pilot__caid_unit": Cell("balance", balance, "CAID", 'CAID(regulator_init="unit")', 200_000,
                                 {"regulator_init": "unit", "target_identities": "sampled"}, group="pilot"),
        "pilot__caid_greedy_target": Cell("balance", balance, "CAID", 'CAID(target_identities="greedy")', 200_000,
                                          {"regulator_init": "default", "target_identities": "greedy"}, group="pilot"),
        "pilot__qmix": Cell("balance", balance, "QMIX", "QMIX", 200_000, group="pilot"),
    }  # fmt: skip
    # issue 13's table: every algorithm of caid_algo on Balance-v0 at 200k steps (random: balance__random)
    for algo in ("QMIX", "VDN", "QPLEX", "CWQMIX", "OWQMIX", "COLA", "VMIX", "RIIT", "ROMA", "RODE", "CAID"):
        cells[f"baselines__{algo.lower()}"] = Cell(
            "balance", balance, algo, algo, 200_000, env_kwargs={"permute_agents": True}, group="baselines"
        )
    for race in ("protoss", "terran", "zerg"):
        env_id = f"cmarl_envs/{race.capitalize()}5Vs5-v0"
        for algo in ("QMIX", "CAID") if race == "protoss" else ("QMIX",):
            cells[f"{race}_5_vs_5__{algo.lower()}"] = Cell(
                f"{race}_5_vs_5", env_id, algo, algo, m, env_kwargs={"permute_agents": True},
                metric="battle_won_mean", group="skirmish",
            )  # fmt: skip
        cells[f"{race}_5_vs_5__random"] = Cell(f"{race}_5_vs_5", env_id, RANDOM, "random", 0,
                                               env_kwargs={"permute_agents": True}, metric="battle_won_mean",
                                               group="skirmish")  # fmt: skip
    cells.update(_table1_cells())
    return cells


#: the paper's Table 1 (issue 25): the CityFlow cities, CAID, its three ablations and QMIX
CITIES = {"jinan_3x4": "cmarl_envs/TrafficJinan3x4-v0", "hangzhou_4x4": "cmarl_envs/TrafficHangzhou4x4-v0",
          "newyork_16x1": "cmarl_envs/TrafficNewyork16x1-v0"}  # fmt: skip
#: the constructor's spelling of the paper's ablations (Section 5.3)
ABLATIONS = {"caid_wo_ai": ("CAID w/o AI", {"identities": "none"}),
             "caid_wo_st": ("CAID w/o ST", {"identities": "greedy"}),
             "caid_wo_cs": ("CAID w/o CS", {"contextual_state": False})}  # fmt: skip
#: Table 1's budget: the paper's 2M steps where the measured cost allows (see study_notes.md, "Table 1's plan")
TABLE1_STEPS = 1_000_000


#: PyTSC's episodes, the paper's: 360-s slices (72 decisions) of one continuing hour of simulation
TABLE1_ENV = {"max_cycles": 72, "continuing": True, "permute_agents": True}


def _table1_cells() -> dict[str, Cell]:
    cells = {}
    q = "network_queue_mean"
    for city, env_id in CITIES.items():
        cells[f"{city}__caid"] = Cell(city, env_id, "CAID", "CAID", TABLE1_STEPS, {}, TABLE1_ENV, q, "table1")
        cells[f"{city}__qmix"] = Cell(city, env_id, "QMIX", "QMIX", TABLE1_STEPS, {}, TABLE1_ENV, q, "table1")
    for name, (label, kwargs) in ABLATIONS.items():
        cells[f"jinan_3x4__{name}"] = Cell("jinan_3x4", CITIES["jinan_3x4"], "CAID", label, TABLE1_STEPS, kwargs,
                                           TABLE1_ENV, q, "table1")  # fmt: skip
    # the pilot that measures the cost per step (20k steps of each) before the long runs
    for algo in ("CAID", "QMIX"):
        cells[f"table1_pilot__{algo.lower()}"] = Cell("jinan_3x4", CITIES["jinan_3x4"], algo, algo, 20_000, {},
                                                      TABLE1_ENV, q, "table1_pilot")  # fmt: skip
    return cells


CELLS = _cells()


def run_name(cell: str, seed: int) -> str:
    return f"{cell}__s{seed}"


def run_spec(cell_name: str, seed: int, cfg: dict[str, Any]) -> RunSpec:
    """The library's spec of one run of the study: the cell's settings, eight envs, the study's evaluation cadence."""
    cell = CELLS[cell_name]
    return RunSpec(
        cell.algo, cell.env_id, seed, cfg["budget"] or cell.steps, env_kwargs=cell.env_kwargs,
        algo_kwargs=cell.algo_kwargs, n_envs=8, eval_every=cfg["eval_every"], eval_episodes=cfg["eval_episodes"],
        final_episodes=cfg["final_episodes"], checkpoint_every=cfg["checkpoint_every"], cell=cell_name,
        task=cell.task, label=cell.label, metric=cell.metric, group=cell.group,
    )  # fmt: skip


def worker(job: tuple[str, int, dict[str, Any]]) -> str:
    """One run in its own process: train or resume it, then write its result file (``caid_algo.experiment``)."""
    cell_name, seed, cfg = job
    record = execute(run_spec(cell_name, seed, cfg), cfg["results"], cfg["checkpoints"], commit=cfg["commit"],
                     machine_name=cfg["machine"], torch_threads=1)  # fmt: skip
    return f"{record['run']}.json: " + summary(record).split(": ", 1)[1]


def snapshot_and_reexec(argv: list[str]) -> None:
    """Copy ``HEAD``'s tree under the checkpoint root and run this command from there."""
    sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.strip()  # fmt: skip
    dest = CHECKPOINTS / "src" / sha
    if not (dest / "COMMIT").exists():
        dest.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "archive", "HEAD"], cwd=ROOT, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
        (dest / "COMMIT").write_text(sha + "\n")
    args = [a for a in argv if a != "--snapshot"]
    if "--results" not in args:
        args += ["--results", str(RESULTS)]
    env = {**os.environ, "PYTHONPATH": str(dest)}
    print(f"running commit {sha} from {dest}", flush=True)
    os.execve(sys.executable, [sys.executable, str(dest / "benchmarks" / "study.py"), *args], env)


def selected(args: argparse.Namespace, cells: Mapping[str, Any] | None = None) -> list[str]:
    """The cells ``--cells`` names, then those of each ``--group``, among ``cells`` (the study's by default)."""
    cells = CELLS if cells is None else cells
    names = list(args.cells or [])
    for group in args.group or []:
        names += [n for n, c in cells.items() if c.group == group and n not in names]
    unknown = [n for n in names if n not in cells]
    if unknown:
        raise SystemExit(f"unknown cells {unknown}; known: {sorted(cells)}")
    return names


def status(results: Path, checkpoints: Path) -> None:
    for name in CELLS:
        done = sorted(results.glob(f"{name}__s*.json"))
        partial = [p for p in sorted(checkpoints.glob(f"{name}__s*")) if not (results / f"{p.name}.json").exists()]
        if done or partial:
            steps = [(p.name.rsplit("__", 1)[1], Checkpoints(p).newest()) for p in partial]
            print(f"{name}: {len(done)} done; in progress: "
                  + ", ".join(f"{s} at {c.name if c else 'start'}" for s, c in steps))  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="train the selected runs that have no result file yet")
    run.add_argument("--group", nargs="+", choices=sorted({c.group for c in CELLS.values()}))
    run.add_argument("--cells", nargs="+", help=f"cells by name: {', '.join(CELLS)}")
    run.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    run.add_argument("--jobs", type=int, default=2, help="runs at a time, one process and one torch thread each")
    run.add_argument("--eval-every", type=int, default=20_000)
    run.add_argument("--eval-episodes", type=int, default=32)
    run.add_argument("--final-episodes", type=int, default=100)
    run.add_argument("--checkpoint-every", type=int, default=50_000)
    run.add_argument("--budget", type=int, default=None, help="env steps per run instead of each cell's (smoke tests)")
    run.add_argument("--results", type=Path, default=RESULTS)
    run.add_argument("--checkpoints", type=Path, default=CHECKPOINTS)
    run.add_argument("--snapshot", action="store_true", help="run HEAD's code from a copy (see the docstring)")
    st = sub.add_parser("status", help="finished and partial runs")
    st.add_argument("--results", type=Path, default=RESULTS)
    st.add_argument("--checkpoints", type=Path, default=CHECKPOINTS)
    sub.add_parser("report", help="write docs/results.md (benchmarks/study_report.py)")
    args, rest = parser.parse_known_args()
    if args.command == "report":
        subprocess.run([sys.executable, str(ROOT / "benchmarks" / "study_report.py"), *rest], check=True)
        return
    if rest:
        parser.error(f"unrecognised arguments: {rest}")
    if args.command == "status":
        status(args.results, args.checkpoints)
        return
    if args.snapshot:
        snapshot_and_reexec(sys.argv[1:])
    args.results.mkdir(parents=True, exist_ok=True)
    cfg = {k: getattr(args, k) for k in ("eval_every", "eval_episodes", "final_episodes", "checkpoint_every", "budget")}
    cfg.update(results=str(args.results), checkpoints=str(args.checkpoints), commit=source_commit(ROOT),
               machine=machine())  # fmt: skip
    names = selected(args)
    # seed-major order: every cell gets its first seed before any gets its second
    jobs = [(n, s, cfg) for s in args.seeds for n in names
            if not (args.results / f"{run_name(n, s)}.json").exists()]  # fmt: skip
    jobs = [j for j in jobs if CELLS[j[0]].algo == RANDOM] + [j for j in jobs if CELLS[j[0]].algo != RANDOM]
    print(f"{len(jobs)} runs to do, {args.jobs} at a time, commit {cfg['commit']}", flush=True)
    # one thread per run for every library the workers import (set before they start: spawned children inherit it)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[var] = "1"
    sys.exit(run_all(jobs, args.jobs))


def run_all(jobs: list[tuple[str, int, dict[str, Any]]], n_jobs: int) -> int:
    """Train ``jobs``, ``n_jobs`` at a time, each in a fresh process (on Python 3.11+); :return: the exit status.

    A run that raises is reported and the others go on. A worker process that dies (the OOM killer,
    a crash in a simulator) ends the runner, and with it the other workers, naming every run not
    finished: rerun it and they resume from their checkpoints. (``multiprocessing.Pool`` would wait
    for a dead worker's result forever.) A SIGTERM to the runner ends its workers too: SIGTERM's
    default would end this process alone and leave them training on, orphaned, beside a restarted
    runner.
    """
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    # a fresh process per run (Python 3.11+; 3.10's executor reuses its processes from run to run)
    fresh = {"max_tasks_per_child": 1} if sys.version_info >= (3, 11) else {}
    executor = ProcessPoolExecutor(n_jobs, mp_context=mp.get_context("spawn"), **fresh)
    failed, finished = [], set()
    try:
        futures = {executor.submit(worker, job): run_name(job[0], job[1]) for job in jobs}
        for future in as_completed(futures):
            try:
                print(future.result(), flush=True)
                finished.add(futures[future])
            except BrokenProcessPool:
                # the executor has ended its other workers too; their runs resume as well
                left = [name for name in futures.values() if name not in finished and name not in failed]
                print(f"a worker process died (killed, or a crash in it); {len(left)} run(s) not finished: "
                      f"{', '.join(left)}. Rerun the same command: the runs resume from their last checkpoints.",
                      flush=True)  # fmt: skip
                return 1
            except Exception as e:  # noqa: BLE001  (one run's error is reported; the others go on)
                failed.append(futures[future])
                print(f"{futures[future]} failed: {type(e).__name__}: {e}", flush=True)
    finally:
        # ProcessPoolExecutor has no public way to stop a running task: end its processes, then shut it down
        for process in list(getattr(executor, "_processes", {}).values()):
            process.terminate()
        executor.shutdown(wait=False, cancel_futures=True)
    if failed:
        print(f"{len(failed)} run(s) failed: {', '.join(failed)}", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    main()
