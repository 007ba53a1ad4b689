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

``--snapshot`` runs the code of the checkout's ``HEAD`` from a copy under the checkpoint
root, so that edits made to the work tree while the study runs do not leak into it; each
result file records the commit it ran.

    python benchmarks/study.py run --group pilot --seeds 0 1 --jobs 2 --snapshot
    python benchmarks/study.py run --group physics --seeds 0 1 2 --jobs 2 --snapshot
    python benchmarks/study.py status
    python benchmarks/study.py report        # docs/results.md and its plots (benchmarks/study_report.py)
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "study"
CHECKPOINTS = Path(os.environ.get("CMARL_STUDY_CACHE", Path.home() / ".cache" / "cmarl" / "study"))
EVAL_SEED, FINAL_SEED, TEST_SEED = 10_000, 10_001, 20_000
RANDOM = "random"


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
    :param group: ``pilot``, ``physics`` or ``skirmish``.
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
        # the pilot: what the paper leaves open (the regulator's start, the target pass's identities)
        "pilot__caid_default": Cell("balance", balance, "CAID", 'CAID(regulator_init="default")', 200_000,
                                    {"regulator_init": "default", "target_identities": "sampled"}, group="pilot"),
        "pilot__caid_unit": Cell("balance", balance, "CAID", 'CAID(regulator_init="unit")', 200_000,
                                 {"regulator_init": "unit", "target_identities": "sampled"}, group="pilot"),
        "pilot__caid_greedy_target": Cell("balance", balance, "CAID", 'CAID(target_identities="greedy")', 200_000,
                                          {"regulator_init": "default", "target_identities": "greedy"}, group="pilot"),
        "pilot__qmix": Cell("balance", balance, "QMIX", "QMIX", 200_000, group="pilot"),
    }  # fmt: skip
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
    return cells


CELLS = _cells()


def run_name(cell: str, seed: int) -> str:
    return f"{cell}__s{seed}"


def source_commit() -> str:
    """The commit of the code that runs: a snapshot's ``COMMIT`` file, else the checkout's ``HEAD`` (``+dirty``)."""
    stamp = ROOT / "COMMIT"
    if stamp.exists():
        return stamp.read_text().strip()
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "caid_algo", "cmarl_envs", "benchmarks/study.py"],
                               cwd=ROOT, capture_output=True, text=True)  # fmt: skip
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except OSError:
        return "unknown"


def make_vec(cell: Cell, distribution: str, n_envs: int = 8):
    import gymnasium

    import cmarl_envs  # noqa: F401  (registers the ids)

    return gymnasium.make_vec(cell.env_id, num_envs=n_envs, context_distribution=distribution, **cell.env_kwargs)


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` atomically (beside, then rename)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def random_policy(env, episodes: int, seed: int) -> dict[str, float]:
    """The mean of every scalar episode statistic of uniformly random allowed actions on ``env``."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    stats: list[dict[str, float]] = []
    running = np.zeros(env.num_envs)
    while len(stats) < episodes:
        mask = obs["action_mask"]
        obs, reward, term, trunc, infos = env.step((rng.random(mask.shape) * mask).argmax(-1))
        running += reward
        for b in np.flatnonzero(term | trunc):
            ep = infos.get("episode", {})
            row = {k: float(v[b]) for k, v in ep.items() if not k.startswith("_") and np.ndim(v[b]) == 0}
            stats.append({**row, "return": float(running[b])})
            running[b] = 0.0
    return {f"{k}_mean": float(np.mean([s[k] for s in stats[:episodes]])) for k in stats[0]}


class Checkpoints:
    """A run's checkpoint folders ``step-N`` (model, replay buffer, progress), the newest kept."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def newest(self) -> Path | None:
        done = sorted(self.root.glob("step-*"), key=lambda p: int(p.name.split("-")[1]))
        return done[-1] if done else None

    def write(self, model: Any, progress: dict[str, Any]) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        final = self.root / f"step-{model.num_timesteps:09d}"
        tmp = self.root / f".tmp-{final.name}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        model.save(str(tmp / "model.zip"))
        model.save_replay_buffer(str(tmp / "replay_buffer.pkl"))
        (tmp / "progress.json").write_text(json.dumps(progress))
        os.replace(tmp, final)  # the folder appears whole or not at all
        for old in self.root.glob("step-*"):
            if old != final:
                shutil.rmtree(old, ignore_errors=True)


def train_run(cell_name: str, seed: int, cfg: dict[str, Any]) -> dict[str, Any]:
    """Train (or resume) one run and return its result record."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    import caid_algo

    cell = CELLS[cell_name]
    name = run_name(cell_name, seed)
    torch.set_num_threads(1)
    ckpts = Checkpoints(Path(cfg["checkpoints"]) / name)
    algo_cls = getattr(caid_algo, cell.algo)
    newest = ckpts.newest()
    progress: dict[str, Any] = {"curve": [], "train_seconds": 0.0, "resumes": 0, "next_eval": 0}
    model = None
    if newest is not None:
        try:
            progress = json.loads((newest / "progress.json").read_text())
            model = algo_cls.load(str(newest / "model.zip"), env=make_vec(cell, "train"))
            model.load_replay_buffer(str(newest / "replay_buffer.pkl"))
        except (OSError, ValueError, KeyError) as err:  # e.g. a checkpoint of an older model-file format
            print(f"{name}: cannot resume from {newest} ({err}); deleting it and starting over", flush=True)
            shutil.rmtree(newest)
            progress, model = {"curve": [], "train_seconds": 0.0, "resumes": 0, "next_eval": 0}, None
    if model is not None:
        progress["resumes"] += 1
        # the env resets restart from a seed: a new one, so that the resumed run does not replay its first contexts
        model.seed = seed + 1_000_003 * progress["resumes"]
        print(f"{name}: resuming at {model.num_timesteps:,} steps from {newest}", flush=True)
    if model is None:
        model = algo_cls(make_vec(cell, "train"), seed=seed, **cell.algo_kwargs)
    eval_env = make_vec(cell, "train")
    segment_start = time.perf_counter()
    seconds_before = progress["train_seconds"]

    def evaluate(n: int, env: Any, eval_seed: int) -> dict[str, float]:
        return model.evaluate(n, env=env, seed=eval_seed)

    class Study(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_ckpt = (model.num_timesteps // cfg["checkpoint_every"] + 1) * cfg["checkpoint_every"]

        def _on_step(self) -> bool:
            steps = self.num_timesteps
            if steps >= progress["next_eval"]:
                progress["next_eval"] += cfg["eval_every"]
                progress["curve"].append({"steps": steps, **evaluate(cfg["eval_episodes"], eval_env, EVAL_SEED)})
            if steps >= self.next_ckpt:
                self.next_ckpt += cfg["checkpoint_every"]
                progress["train_seconds"] = seconds_before + time.perf_counter() - segment_start
                ckpts.write(model, progress)
            return True

    budget = cfg["budget"] or cell.steps
    model.learn(budget - model.num_timesteps, callback=Study(), reset_num_timesteps=False)
    train_seconds = seconds_before + time.perf_counter() - segment_start
    progress["curve"].append({"steps": model.num_timesteps, **evaluate(cfg["eval_episodes"], eval_env, EVAL_SEED)})
    final_train = evaluate(cfg["final_episodes"], eval_env, FINAL_SEED)
    test_env = make_vec(cell, "test")
    final_test = evaluate(cfg["final_episodes"], test_env, TEST_SEED)
    model.save(str(ckpts.root / "final.zip"))
    for env in (eval_env, test_env, model.get_env()):
        env.close()
    return {
        "steps": model.num_timesteps, "train_seconds": train_seconds, "resumes": progress["resumes"],
        "curve": progress["curve"], "final_train": final_train, "final_test": final_test,
        "torch": torch.__version__, "hparams": model.hparams,
    }  # fmt: skip


def random_run(cell_name: str, seed: int, cfg: dict[str, Any]) -> dict[str, Any]:
    cell = CELLS[cell_name]
    envs = make_vec(cell, "train"), make_vec(cell, "test")
    final_train = random_policy(envs[0], cfg["final_episodes"], FINAL_SEED + seed)
    final_test = random_policy(envs[1], cfg["final_episodes"], TEST_SEED + seed)
    for env in envs:
        env.close()
    return {"steps": 0, "train_seconds": 0.0, "resumes": 0, "curve": [{"steps": 0, **final_train}],
            "final_train": final_train, "final_test": final_test, "torch": "", "hparams": {}}  # fmt: skip


def worker(job: tuple[str, int, dict[str, Any]]) -> str:
    """One run in its own process: train or resume it, then write its result file."""
    cell_name, seed, cfg = job
    cell = CELLS[cell_name]
    fn = random_run if cell.algo == RANDOM else train_run
    result = fn(cell_name, seed, cfg)
    record = {
        "run": run_name(cell_name, seed), "cell": cell_name, "task": cell.task, "label": cell.label,
        "algo": cell.algo, "seed": seed, "budget": cfg["budget"] or cell.steps, "env_id": cell.env_id,
        "env_kwargs": cell.env_kwargs, "algo_kwargs": cell.algo_kwargs, "metric": cell.metric,
        "group": cell.group, "commit": cfg["commit"], "machine": cfg["machine"],
        "eval": {k: cfg[k] for k in ("eval_every", "eval_episodes", "final_episodes")},
        "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"), **result,
    }  # fmt: skip
    out = Path(cfg["results"]) / f"{record['run']}.json"
    write_json(out, record)
    score = result["final_train"].get(cell.metric, float("nan"))
    return (f"{out.name}: return {result['final_train']['return_mean']:.2f} (train) "
            f"{result['final_test']['return_mean']:.2f} (test), {cell.metric} {score:.3f}, "
            f"{result['train_seconds'] / 60:.1f} min")  # fmt: skip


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


def selected(args: argparse.Namespace) -> list[str]:
    names = list(args.cells or [])
    for group in args.group or []:
        names += [n for n, c in CELLS.items() if c.group == group and n not in names]
    unknown = [n for n in names if n not in CELLS]
    if unknown:
        raise SystemExit(f"unknown cells {unknown}; known: {sorted(CELLS)}")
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
    cfg.update(results=str(args.results), checkpoints=str(args.checkpoints), commit=source_commit(),
               machine=f"{platform.machine()}, {os.cpu_count()} cores")  # fmt: skip
    names = selected(args)
    # seed-major order: every cell gets its first seed before any gets its second
    jobs = [(n, s, cfg) for s in args.seeds for n in names
            if not (args.results / f"{run_name(n, s)}.json").exists()]  # fmt: skip
    jobs = [j for j in jobs if CELLS[j[0]].algo == RANDOM] + [j for j in jobs if CELLS[j[0]].algo != RANDOM]
    print(f"{len(jobs)} runs to do, {args.jobs} at a time, commit {cfg['commit']}", flush=True)
    # one thread per run for every library the workers import (set before they start: spawned children inherit it)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[var] = "1"
    with mp.get_context("spawn").Pool(args.jobs, maxtasksperchild=1) as pool:
        for line in pool.imap_unordered(worker, jobs):
            print(line, flush=True)


if __name__ == "__main__":
    main()
