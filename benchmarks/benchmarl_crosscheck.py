"""BenchMARL's algorithms on our tasks beside ours and beside VMAS (issue 26): three cross-checks, resumable.

Groups of runs (a run is a cell and a seed, ``<cell>__s<seed>``):

- ``qmix``: QMIX on ``Balance-v0`` (permuted agents, ``"train"`` contexts), 300k env steps:
  ours (``caid_algo``, the CAID paper's Table 2, the study's ``balance__qmix``), BenchMARL's
  QMIX with its own defaults, and BenchMARL's QMIX with Table 2 where BenchMARL exposes the
  same knob (:data:`MATCHED_QMIX`; left apart: BenchMARL's agent is an MLP [256, 256] where
  ours is a GRU of 64, and its target is TD(0) where ours is TD(lambda=0.6)).
- ``fidelity``: BenchMARL's MAPPO (its defaults) on our ``cmarl/balance`` and on VMAS's
  ``vmas/balance`` (BenchMARL's own config), 1M frames. Both episodes are 100 steps, too few
  to reach balance's goal in most contexts (lifting at full force reaches the default context's
  lowest goal after 136 steps; 7 of 81 "train" contexts within 100, ``benchmarks/balance_reach.py``):
  compare returns; success says little here.
- ``skirmish``: BenchMARL's MAPPO on our ``protoss/terran/zerg_5_vs_5``, 1M frames, greedy win
  rate beside SMACv2's MAPPO at 1M (:data:`SMACV2_MAPPO`).

Every BenchMARL run checkpoints under ``~/.cache/cmarl/benchmarl/<run>/`` (BenchMARL's own
checkpoints: model, optimiser, replay buffer, collector; the curve rides in them) every
``--checkpoint-every`` frames and resumes from the newest after a kill; ours resumes through
``caid_algo.experiment`` as the study's runs do. A finished run writes
``benchmarks/results/benchmarl/<run>.json`` (the curve of greedy evaluations on ``"train"``
contexts, the final greedy evaluation on ``"train"`` and ``"test"`` contexts for our tasks,
the settings, commit and wall time); runs with a result file are skipped.

Run it at low priority on a shared machine: this script sets ``nice 19`` and, where the kernel
groups by session (autogroup), lowers its session too (as ``benchmarks/study.py`` advises).

    python benchmarks/benchmarl_crosscheck.py run --group qmix --seeds 0 1 2
    python benchmarks/benchmarl_crosscheck.py run --group fidelity skirmish --seeds 0 1 2
    python benchmarks/benchmarl_crosscheck.py status
    python benchmarks/benchmarl_crosscheck.py run --cells balance__qmix_benchmarl --seeds 0 --budget 1200 \\
        --results /tmp/xc --checkpoints /tmp/xc-ckpt     # a smoke run
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cmarl_envs.benchmarl  # noqa: E402, F401, I001  (before benchmarl: TorchRL's names for BenchMARL 1.5.2)
from benchmarl.experiment.callback import Callback  # noqa: E402
from crosscheck_cells import CELLS, EVAL_EPISODES, LABELS, SMACV2_MAPPO, Cell  # noqa: E402  (benchmarks/)
from study import run_name, selected  # noqa: E402

from cmarl_envs.core.cache import write_text_atomic  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "benchmarl"
CHECKPOINTS = Path(os.environ.get("CMARL_BENCHMARL_CACHE", Path.home() / ".cache" / "cmarl" / "benchmarl"))


def lower_priority() -> None:
    """``nice 19``, and the session's autogroup too where the kernel schedules by session."""
    try:
        os.nice(19 - os.nice(0))
    except OSError:
        pass
    try:
        Path("/proc/self/autogroup").write_text("19")
    except OSError:
        pass


def commit() -> str:
    from caid_algo.experiment import source_commit

    return source_commit(ROOT)


# ----------------------------------------------------------------------------- our QMIX
def run_ours(cell_name: str, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    """Our QMIX through ``caid_algo.experiment`` (its own checkpoints and resume), as the study's ``balance__qmix``."""
    from caid_algo.experiment import RunSpec, execute, machine

    cell = CELLS[cell_name]
    spec = RunSpec(
        "QMIX", "cmarl_envs/Balance-v0", seed, args.budget or cell.budget, env_kwargs={"permute_agents": True},
        n_envs=8, eval_every=args.budget or cell.eval_every, eval_episodes=EVAL_EPISODES,
        final_episodes=args.final_episodes, checkpoint_every=args.budget or cell.checkpoint_every, cell=cell_name,
        task=cell.task, label=LABELS[cell_name], group=cell.group,
    )  # fmt: skip
    return execute(spec, str(args.results), str(args.checkpoints), commit=commit(), machine_name=machine(),
                   torch_threads=1)  # fmt: skip


# ----------------------------------------------------------------------------- BenchMARL
def first_episode_stats(rollouts: Any) -> dict[str, float]:
    """Means over envs of each env's first finished episode (return, our statistics); ``rollouts`` is a ``[B, T]``
    tensordict or a list of ``[T_i]`` ones (BenchMARL's evaluation cuts each env's rollout at its first done)."""
    import math

    per_env = list(rollouts.unbind(0)) if not isinstance(rollouts, list) else rollouts
    rows: list[dict[str, float]] = []
    for r in per_env:
        done = r.get(("next", "done"))[..., 0]
        if not bool(done.any()):
            continue
        t = int(done.float().argmax())
        row = {"return": float(r.get(("next", "agents", "reward"))[: t + 1, ..., 0].mean(-1).sum())}
        if ("next", "episode") in r.keys(True):
            row.update({k: float(v[t, 0]) for k, v in r.get(("next", "episode")).items()})
        rows.append(row)
    out: dict[str, float] = {"episodes": len(rows)}
    for key in rows[0] if rows else ["return"]:
        out[key] = sum(row[key] for row in rows) / len(rows) if rows else math.nan
    return out


class Curve(Callback):
    """Keeps each greedy evaluation (frames, its first episodes' statistics); rides in BenchMARL's checkpoints."""

    def __init__(self) -> None:
        super().__init__()
        self.points: list[dict[str, Any]] = []

    def on_evaluation_end(self, rollouts: list[Any]) -> None:
        self.points.append({"frames": int(self.experiment.total_frames), **first_episode_stats(rollouts)})

    def on_state_dict(self, state_dict: dict[str, Any]) -> None:
        state_dict["cmarl_curve"] = list(self.points)

    def on_load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.points = list(state_dict.get("cmarl_curve", []))


def benchmarl_experiment(cell: Cell, seed: int, budget: int, folder: Path, curve: Any) -> Any:
    """BenchMARL's experiment of ``cell``, resumed from the newest checkpoint under ``folder`` if there is one."""
    from benchmarl.algorithms import MappoConfig, QmixConfig
    from benchmarl.environments import task_config_registry
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    algorithm = {"qmix": QmixConfig, "mappo": MappoConfig}[cell.algorithm].get_from_yaml()
    cfg = ExperimentConfig.get_from_yaml()
    for key, value in cell.experiment.items():
        setattr(cfg, key, value)
    cfg.max_n_frames = budget
    cfg.loggers, cfg.render, cfg.create_json = ["csv"], False, True
    cfg.evaluation, cfg.evaluation_episodes = True, EVAL_EPISODES
    per_batch = cfg.collected_frames_per_batch(algorithm.on_policy())
    eval_every, checkpoint_every = cell.eval_every, cell.checkpoint_every
    if budget < 2 * per_batch:  # a smoke run (--budget): two small batches, a few updates, a small buffer
        n_envs = cfg.n_envs_per_worker(algorithm.on_policy())
        per_batch = max(n_envs, budget // 2 // n_envs * n_envs)
        cfg.on_policy_collected_frames_per_batch = cfg.off_policy_collected_frames_per_batch = per_batch
        cfg.on_policy_minibatch_size = min(cfg.on_policy_minibatch_size, per_batch)
        cfg.on_policy_n_minibatch_iters, cfg.off_policy_n_optimizer_steps = 1, 2
        cfg.off_policy_train_batch_size = min(cfg.off_policy_train_batch_size, per_batch)
        cfg.off_policy_memory_size = min(cfg.off_policy_memory_size, 10 * budget)
        eval_every = checkpoint_every = per_batch
    cfg.evaluation_interval = max(per_batch, min(eval_every, budget) // per_batch * per_batch)
    cfg.checkpoint_interval = max(per_batch, min(checkpoint_every, budget) // per_batch * per_batch)
    cfg.keep_checkpoints_num, cfg.checkpoint_at_end = 2, True
    cfg.save_folder = str(folder)
    saved = checkpoints(folder)
    for path in saved[:-2]:  # BenchMARL forgets, after a restore, the files it saved before it: keep its two
        path.unlink()
    saved = saved[-2:]
    task = task_config_registry[cell.task].get_from_yaml()
    mlp = MlpConfig.get_from_yaml()
    while True:
        cfg.restore_file = str(saved[-1]) if saved else None
        try:
            return Experiment(task=task, algorithm_config=algorithm, model_config=mlp, critic_model_config=mlp,
                              seed=seed, config=cfg, callbacks=[curve])  # fmt: skip
        except (RuntimeError, EOFError) as e:  # torch.save is not atomic: a kill mid-write leaves a truncated file
            if len(saved) < 2:
                raise
            print(f"{saved[-1]} does not load ({e}); resuming from {saved[-2].name}", flush=True)
            saved = saved[:-1]


def checkpoints(folder: Path) -> list[Path]:
    """BenchMARL's checkpoints under ``folder``, oldest first (by frames, not by name)."""
    return sorted(folder.glob("*/checkpoints/checkpoint_*.pt"), key=lambda p: int(p.stem.split("_")[1]))


def config_fingerprints(cell: Cell) -> dict[str, str]:
    """SHA-256 of each YAML file BenchMARL composes ``cell``'s run from (task, algorithm, experiment, model)."""
    import benchmarl

    from cmarl_envs.benchmarl import task_yaml

    conf = Path(benchmarl.__file__).parent / "conf"
    family_name, task = cell.task.split("/")
    files = {
        "task": task_yaml(task) if family_name == "cmarl" else conf / "task" / family_name / f"{task}.yaml",
        "algorithm": conf / "algorithm" / f"{cell.algorithm}.yaml",
        "experiment": conf / "experiment" / "base_experiment.yaml",
        "model": conf / "model" / "layers" / "mlp.yaml",
    }
    return {k: hashlib.sha256(path.read_bytes()).hexdigest() for k, path in files.items()}


def greedy_evaluation(experiment: Any, task: str, distribution: str, episodes: int, seed: int) -> dict[str, float]:
    """The trained policy, greedy, on ``episodes`` fresh episodes of our task with ``distribution`` contexts."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from cmarl_envs.core.registry import family
    from cmarl_envs.torchrl import make_torchrl_env

    config = {**experiment.task.config, "context_distribution": distribution}
    if family(task) == "physics":
        config["continuous_actions"] = experiment.continuous_actions
    env = make_torchrl_env(task, episodes, seed=10_000 + seed, **config)
    try:
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            rollout = env.rollout(experiment.max_steps, policy=experiment.policy, break_when_any_done=False)
    finally:
        env.close()
    return first_episode_stats(rollout)


def check_resumable(folder: Path, settings: dict[str, Any]) -> None:
    """Record the settings a checkpoint folder trains under; refuse to resume one made under others.

    BenchMARL restores a checkpoint into whatever experiment it is given: one saved by a run of another
    budget (a smoke run's smaller replay buffer, say) fails deep inside TorchRL, or trains on silently.
    """
    record = folder / "cmarl_settings.json"
    if record.exists():
        saved = json.loads(record.read_text())
        # a folder recorded before a setting was recorded is checked on those it has
        differ = sorted(k for k in saved if saved[k] != settings.get(k))
        if differ:
            raise SystemExit(
                f"{folder}: its checkpoints were made with {', '.join(f'{k}={saved.get(k)!r}' for k in differ)}, "
                f"this run asks for {', '.join(f'{k}={settings.get(k)!r}' for k in differ)}; delete the folder "
                "to start afresh or pass --checkpoints elsewhere"
            )
        return
    if any(folder.iterdir()):
        raise SystemExit(f"{folder}: holds checkpoints of unknown settings; delete it or pass --checkpoints elsewhere")
    write_text_atomic(record, json.dumps(settings, indent=1) + "\n")


def run_benchmarl(cell_name: str, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    cell = CELLS[cell_name]
    run = run_name(cell_name, seed)
    folder = args.checkpoints / run
    folder.mkdir(parents=True, exist_ok=True)
    budget = args.budget or cell.budget
    settings = {"cell": cell_name, "seed": seed, "budget": budget, "cell_settings": repr(cell),
                "eval_episodes": EVAL_EPISODES, "configs": config_fingerprints(cell)}  # fmt: skip
    check_resumable(folder, settings)
    curve = Curve()
    start = time.time()
    experiment = benchmarl_experiment(cell, seed, budget, folder, curve)
    resumed_at = int(experiment.total_frames)
    experiment.run()
    record: dict[str, Any] = {
        "run": run, "cell": cell_name, "group": cell.group, "task": cell.task, "algorithm": cell.algorithm,
        "runner": "benchmarl", "seed": seed, "budget": budget, "frames": int(experiment.total_frames),
        "resumed_at_frames": resumed_at, "experiment_overrides": cell.experiment,
        "algorithm_config": {k: repr(v) for k, v in vars(experiment.algorithm_config).items()},
        "task_config": experiment.task.config, "commit": commit(), "wall_s_this_session": time.time() - start,
        "curve": curve.points,
    }  # fmt: skip
    family_name, task = cell.task.split("/")
    if family_name == "cmarl":
        record["final"] = {
            d: greedy_evaluation(experiment, task, d, args.final_episodes, seed) for d in ("train", "test")
        }
    if task in SMACV2_MAPPO:
        record["smacv2_mappo_win_rate_1m"] = SMACV2_MAPPO[task]
    return record


# ----------------------------------------------------------------------------- the runner
def run_one(cell_name: str, seed: int, args: argparse.Namespace) -> None:
    args.results.mkdir(parents=True, exist_ok=True)
    if CELLS[cell_name].runner == "ours":
        run_ours(cell_name, seed, args)  # writes its own result file
        return
    record = run_benchmarl(cell_name, seed, args)
    out = args.results / f"{run_name(cell_name, seed)}.json"
    write_text_atomic(out, json.dumps(record, indent=1, default=str) + "\n")  # whole or absent
    print(f"wrote {out}", flush=True)
    for path in checkpoints(args.checkpoints / run_name(cell_name, seed))[:-1]:  # keep the final policy only
        path.unlink()  # (an off-policy checkpoint holds the whole replay buffer: 1.5 GB at BenchMARL's 1M)


def status(args: argparse.Namespace) -> None:
    for name in CELLS:
        for path in sorted(args.checkpoints.glob(f"{name}__s*")):
            done = (args.results / f"{path.name}.json").exists()
            saved = checkpoints(path) + sorted(path.glob("step-*"))  # step-<9 digits>: by name is by steps
            newest = saved[-1].name if saved else "-"
            print(f"{path.name}: {'done' if done else 'in progress'}; newest checkpoint {newest}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="train the selected runs that have no result file yet, one after another")
    run.add_argument("--group", nargs="+", choices=sorted({c.group for c in CELLS.values()}))
    run.add_argument("--cells", nargs="+", help=f"cells by name: {', '.join(CELLS)}")
    run.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    run.add_argument("--budget", type=int, default=None, help="env steps per run instead of each cell's (smoke)")
    run.add_argument("--final-episodes", type=int, default=100)
    run.add_argument("--results", type=Path, default=RESULTS)
    run.add_argument("--checkpoints", type=Path, default=CHECKPOINTS)
    one = sub.add_parser("one", help="one run in this process (what `run` starts for each)")
    one.add_argument("cell", choices=sorted(CELLS))
    one.add_argument("seed", type=int)
    for p in (one,):
        p.add_argument("--budget", type=int, default=None)
        p.add_argument("--final-episodes", type=int, default=100)
        p.add_argument("--results", type=Path, default=RESULTS)
        p.add_argument("--checkpoints", type=Path, default=CHECKPOINTS)
    st = sub.add_parser("status", help="finished and partial runs")
    st.add_argument("--results", type=Path, default=RESULTS)
    st.add_argument("--checkpoints", type=Path, default=CHECKPOINTS)
    args = parser.parse_args()
    if args.command == "status":
        status(args)
        return
    lower_priority()
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    if args.command == "one":
        import torch

        torch.set_num_threads(1)
        run_one(args.cell, args.seed, args)
        return
    names = selected(args, CELLS)
    jobs = [(n, s) for s in args.seeds for n in names if not (args.results / f"{run_name(n, s)}.json").exists()]
    print(f"{len(jobs)} runs to do, one at a time, commit {commit()}", flush=True)
    failed = []
    for cell_name, seed in jobs:  # a fresh process per run: a crash or a kill loses that run's last minutes only
        extra = ["--final-episodes", str(args.final_episodes), "--results", str(args.results),
                 "--checkpoints", str(args.checkpoints)]  # fmt: skip
        extra += ["--budget", str(args.budget)] if args.budget else []
        code = subprocess.call([sys.executable, str(Path(__file__).resolve()), "one", cell_name, str(seed), *extra])
        if code != 0:
            failed.append(run_name(cell_name, seed))
            print(f"{run_name(cell_name, seed)} failed with exit status {code}; rerun to resume it", flush=True)
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
