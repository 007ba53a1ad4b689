"""Learning curves of CAID, QMIX, VDN and QPLEX on two contextual tasks, three seeds each.

Every run trains one algorithm with the Table 2 defaults (8 envs, batch 128 episodes,
epsilon 1.0 to 0.05 over 50,000 steps, ...) for ``--steps`` env steps. Every
``--eval-every`` steps it plays ``--eval-episodes`` greedy episodes on contexts drawn from
the ``"train"`` distribution (the curve); at the end ``--final-episodes`` greedy episodes on
``"train"`` contexts and as many on ``"test"`` contexts (never seen in training).

Tasks (see ``TASKS``): ``balance`` with a fixed agent numbering, and ``protoss_5_vs_5``
with ``permute_agents=True``, so which unit type stands behind which agent name changes
every episode (the situation CAID's identities are for).

Each run writes ``<out>/<task>__<algo>__s<seed>.json`` and is skipped when that file exists,
so the benchmark can be run in pieces; runs go ``--jobs`` at a time, one torch thread each.
``--report`` (also done after the runs) writes ``results.md`` and its plot
``results_learning.png`` into the ``--out`` folder from whatever JSON files there are (needs
matplotlib, in the ``bench`` extra). The paper-budget study with its statistics is
``benchmarks/study.py``, whose report is ``docs/results.md``.

    python benchmarks/learning.py --steps 100000 --jobs 2
    python benchmarks/learning.py --report
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import subprocess
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ALGOS = ("CAID", "QMIX", "VDN", "QPLEX")
RANDOM = "random"  # uniform over the allowed actions, no training: the floor every curve should leave
#: name -> (Gymnasium id, env kwargs, the metric shown beside the return)
TASKS: dict[str, tuple[str, dict[str, Any], str | None]] = {
    "balance": ("cmarl_envs/Balance-v0", {"permute_agents": False}, "success_mean"),
    "protoss_5_vs_5": ("cmarl_envs/Protoss5Vs5-v0", {"permute_agents": True}, "battle_won_mean"),
}
EVAL_SEED, TEST_SEED = 10_000, 20_000
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "learning"


def commit() -> str:
    """The checkout's commit, with ``+dirty`` when it has uncommitted changes."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "caid_algo", "cmarl_envs"], cwd=ROOT,
                               capture_output=True, text=True)  # fmt: skip
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except OSError:
        return "unknown"


def vec(task: str, n_envs: int, distribution: str = "train"):
    """``n_envs`` episodes of ``task`` in the family's native vector env."""
    import gymnasium

    import cmarl_envs  # noqa: F401  (registers the ids)

    env_id, kwargs, _ = TASKS[task]
    return gymnasium.make_vec(env_id, num_envs=n_envs, context_distribution=distribution, **kwargs)


def random_policy(env, episodes: int, seed: int) -> dict[str, float]:
    """Mean return (and every scalar episode metric) of uniformly random allowed actions on ``env``."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    returns, stats, running = [], [], np.zeros(env.num_envs)
    while len(returns) < episodes:
        mask = obs["action_mask"]
        obs, reward, term, trunc, infos = env.step((rng.random(mask.shape) * mask).argmax(-1))
        running += reward
        for b in np.flatnonzero(term | trunc):
            returns.append(float(running[b]))
            running[b] = 0.0
            ep = infos.get("cmarl_episode", {})
            stats.append({k: float(v[b]) for k, v in ep.items() if not k.startswith("_") and np.ndim(v[b]) == 0})
    out = {"return_mean": float(np.mean(returns[:episodes]))}
    for k in stats[0] if stats else {}:
        if k != "return":
            out[f"{k}_mean"] = float(np.mean([s[k] for s in stats[:episodes] if k in s]))
    return out


def run_random(task: str, seed: int, cfg: dict[str, Any]) -> dict[str, Any]:
    """The random policy's "final" evaluations, in the same format as a trained run's."""
    envs = vec(task, 8), vec(task, 8, "test")
    final_train = random_policy(envs[0], cfg["final_episodes"], EVAL_SEED + 1 + seed)
    final_test = random_policy(envs[1], cfg["final_episodes"], TEST_SEED + seed)
    for env in envs:
        env.close()
    return {
        "task": task, "algo": RANDOM, "seed": seed, "steps": 0, "train_seconds": 0.0,
        "curve": [{"steps": 0, **final_train}], "final_train": final_train, "final_test": final_test,
        "commit": cfg["commit"], "torch": "", "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }  # fmt: skip


def run_one(job: tuple[str, str, int, dict[str, Any]]) -> dict[str, Any]:
    """Train one ``(task, algo, seed)`` and return its curve and final evaluations."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    import caid_algo

    task, algo, seed, cfg = job
    if algo == RANDOM:
        return run_random(task, seed, cfg)
    torch.set_num_threads(1)
    model = getattr(caid_algo, algo)(vec(task, 8), seed=seed)
    eval_env = vec(task, 8)
    curve: list[dict[str, float]] = []

    class Curve(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next = 0

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next:
                self.next += cfg["eval_every"]
                curve.append(
                    {"steps": self.num_timesteps, **model.evaluate(cfg["eval_episodes"], env=eval_env, seed=EVAL_SEED)}
                )
            return True

    start = time.perf_counter()
    model.learn(cfg["steps"], callback=Curve())
    train_time = time.perf_counter() - start
    curve.append({"steps": model.num_timesteps, **model.evaluate(cfg["eval_episodes"], env=eval_env, seed=EVAL_SEED)})
    final_train = model.evaluate(cfg["final_episodes"], env=eval_env, seed=EVAL_SEED + 1)
    test_env = vec(task, 8, "test")
    final_test = model.evaluate(cfg["final_episodes"], env=test_env, seed=TEST_SEED)
    for env in (eval_env, test_env, model.get_env()):
        env.close()
    return {
        "task": task, "algo": algo, "seed": seed, "steps": model.num_timesteps, "train_seconds": train_time,
        "curve": curve, "final_train": final_train, "final_test": final_test, "commit": cfg["commit"],
        "torch": torch.__version__, "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }  # fmt: skip


def _worker(job: tuple[str, str, int, dict[str, Any]]) -> str:
    task, algo, seed, cfg = job
    result = run_one(job)
    path = Path(cfg["out"]) / f"{task}__{algo}__s{seed}.json"
    path.write_text(json.dumps(result, indent=1))
    return f"{path.name}: {result['final_train']['return_mean']:.2f} train, {result['train_seconds']:.0f} s"


def load_results(out: Path) -> list[dict[str, Any]]:
    return [json.loads(p.read_text()) for p in sorted(out.glob("*.json"))]


def _mean_std(values: list[float]) -> str:
    return f"{np.mean(values):.2f} ± {np.std(values):.2f}" if values else "n/a"


def report(out: Path, doc: Path, plot: Path) -> None:
    """Write the table of final returns and the learning-curve plot from the runs in ``out``."""
    results = load_results(out)
    if not results:
        raise SystemExit(f"no results in {out}: run the benchmark first")
    by: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in results:
        by.setdefault((r["task"], r["algo"]), []).append(r)
    _plot(by, plot)
    steps = sorted({r["steps"] for r in results if r["algo"] != RANDOM})
    torch_version = next((r["torch"] for r in results if r["torch"]), "")
    lines = [
        "# Learning results",
        "",
        "Written by `python benchmarks/learning.py --report` from the runs in "
        f"`{os.path.relpath(out, ROOT)}` (one JSON file per run: its curve, final evaluations, commit and "
        "timing). Regenerate them with `python benchmarks/learning.py --steps N --jobs 2`; the "
        "module docstring says what each run does.",
        "",
        f"- Runs: {len(results)}, at commits {', '.join(sorted({r['commit'] for r in results}))}, "
        f"finished {min(r['finished'] for r in results)} to {max(r['finished'] for r in results)} (UTC), "
        f"torch {torch_version}, one torch thread per run, {platform.processor() or platform.machine()}.",
        f"- Env steps per run: {', '.join(f'{s:,}' for s in steps)} (the budget, rounded up to whole vector "
        "steps). Table 2 defaults for every algorithm: 8 envs, batch 128 episodes, one update per 8 "
        "episodes, epsilon 1.0 to 0.05 over 50,000 steps, TD(lambda 0.6), Adam 1e-3.",
        '- Greedy evaluation. The curve is the mean return of the evaluation episodes on `"train"` '
        'contexts, taken every few thousand steps. The final columns are new episodes on `"train"` '
        'contexts and on `"test"` contexts, which training never samples.',
        "- Each cell is the mean ± standard deviation over seeds (population std, n = seeds).",
        "",
        f"![learning curves]({plot.name})",
        "",
    ]
    for task, (env_id, kwargs, metric) in TASKS.items():
        rows = [(algo, by[(task, algo)]) for algo in (*ALGOS, RANDOM) if (task, algo) in by]
        if not rows:
            continue
        lines += [f"## {task}", "", f"`{env_id}` with `{kwargs}`.", ""]
        head = "| algorithm | seeds | final return (train) | final return (test) |"
        if metric:
            head += f" {metric} (train) | {metric} (test) |"
        head += " best curve point | train minutes |"
        lines += [head, "|" + "---|" * (head.count("|") - 1)]
        for algo, runs in rows:
            cells = [
                algo,
                str(len(runs)),
                _mean_std([r["final_train"]["return_mean"] for r in runs]),
                _mean_std([r["final_test"]["return_mean"] for r in runs]),
            ]
            if metric:
                cells += [
                    _mean_std([r["final_train"].get(metric, np.nan) for r in runs]),
                    _mean_std([r["final_test"].get(metric, np.nan) for r in runs]),
                ]
            best = [max(p["return_mean"] for p in r["curve"]) for r in runs]
            cells += [_mean_std(best), f"{np.mean([r['train_seconds'] for r in runs]) / 60:.1f}"]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    doc.write_text("\n".join(lines) + "\n" + _notes())
    print(f"wrote {doc} and {plot}")


def _notes() -> str:
    note = ROOT / "benchmarks" / "learning_notes.md"
    return "\n" + note.read_text() if note.exists() else ""


def _plot(by: dict[tuple[str, str], list[dict[str, Any]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(TASKS), figsize=(6 * len(TASKS), 4))
    for ax, task in zip(np.atleast_1d(axes), TASKS):
        floor = by.get((task, RANDOM))
        if floor:
            level = np.mean([r["final_train"]["return_mean"] for r in floor])
            ax.axhline(level, color="gray", linestyle="--", label="random policy")
        for algo in ALGOS:
            runs = by.get((task, algo))
            if not runs:
                continue
            n = min(len(r["curve"]) for r in runs)
            x = np.array([p["steps"] for p in runs[0]["curve"][:n]])
            y = np.array([[p["return_mean"] for p in r["curve"][:n]] for r in runs])
            ax.plot(x, y.mean(0), label=f"{algo} ({len(runs)} seeds)")
            ax.fill_between(x, y.min(0), y.max(0), alpha=0.15)
        ax.set_title(task)
        ax.set_xlabel("env steps")
        ax.set_ylabel("greedy return (train contexts)")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=100_000, help="env steps per run")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--algos", nargs="+", default=[*ALGOS, RANDOM], choices=[*ALGOS, RANDOM])
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--eval-episodes", type=int, default=16)
    parser.add_argument("--final-episodes", type=int, default=64)
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time, each in its own process")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="where the runs' JSON files go")
    parser.add_argument("--report", action="store_true", help="only write docs/results.md from existing runs")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    # docs/results.md is the study's page (benchmarks/study.py); this report stays beside its runs
    doc, plot = args.out / "results.md", args.out / "results_learning.png"
    if not args.report:
        cfg = {k: getattr(args, k) for k in ("steps", "eval_every", "eval_episodes", "final_episodes")}
        cfg.update(out=str(args.out), commit=commit())
        jobs = [
            (task, algo, seed, cfg)
            for seed in args.seeds
            for task in args.tasks
            for algo in args.algos
            if not (args.out / f"{task}__{algo}__s{seed}.json").exists()
        ]
        print(f"{len(jobs)} runs to do, {args.jobs} at a time")
        with mp.get_context("spawn").Pool(args.jobs, maxtasksperchild=1) as pool:
            for line in pool.imap_unordered(_worker, jobs):
                print(line, flush=True)
    report(args.out, doc, plot)


if __name__ == "__main__":
    main()
