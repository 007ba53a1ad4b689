"""``docs/results.md`` and its plots from the study's result files (``benchmarks/results/study``).

Statistics as the field reports them (Agarwal et al., NeurIPS 2021), computed with ``rliable``:
per task, the mean over seeds with a 95 % stratified-bootstrap confidence interval, at every
curve point and at the end; across tasks, the interquartile mean (IQM) of a score (a win or
success rate, or the return scaled to 0 at the random policy and 1 at the best run) with its
95 % stratified-bootstrap interval, and the probability that CAID improves on QMIX (its
interval too). Nothing here is trained; it reads whatever result files exist, so the page
can be rebuilt at any point of the study.

    python benchmarks/study_report.py                 # or: python benchmarks/study.py report
    python benchmarks/study_report.py --results DIR --docs DIR
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "study"
NOTES = ROOT / "benchmarks" / "study_notes.md"
REPS = 20_000  # bootstrap resamples
BOOTSTRAP_SEED = 0
#: SMACv2's published QMIX test win rates (oxwhirl/smacv2, smac2_training_results.pkl, mean over seeds)
SMACV2_QMIX = {
    "protoss_5_vs_5": {1_000_000: 0.33, 2_000_000: 0.50, 10_000_000: 0.69},
    "terran_5_vs_5": {1_000_000: 0.52, 2_000_000: 0.58, 10_000_000: 0.63},
    "zerg_5_vs_5": {1_000_000: 0.41, 2_000_000: 0.41, 10_000_000: 0.38},
}
COMPARED = ("CAID", "QMIX")  # the pair of the aggregate table and the probability of improvement

Run = dict[str, Any]


def load(results: Path) -> list[Run]:
    """The result files, each curve with one point per step (files written before the fix in
    ``caid_algo.experiment.run`` repeat the final point, which would count twice in a curve's mean)."""
    runs = [json.loads(p.read_text()) for p in sorted(results.glob("*.json"))]
    for r in runs:
        r["curve"] = list({p["steps"]: p for p in r.get("curve", [])}.values())  # the later point of a step wins
    return runs


def by_cell(runs: list[Run]) -> dict[tuple[str, str], list[Run]]:
    """``(group, task) -> label -> runs`` flattened to ``{(task, label): runs}`` within each group."""
    out: dict[tuple[str, str], list[Run]] = defaultdict(list)
    for r in runs:
        out[(r["cell"], r["label"])].append(r)
    return out


def interval_estimates(scores: dict[str, Any], func: Any, reps: int = 0) -> tuple[dict, dict]:
    """``rliable.library.get_interval_estimates`` with a fixed bootstrap seed, so that a rebuilt page gives the
    same intervals from the same files. Its ``StratifiedBootstrap`` draws from NumPy's global generator (its
    ``random_state`` argument does not reach those draws and is deprecated in ``arch``), so that generator is
    seeded, afresh for each estimate: an interval does not depend on how many were computed before it."""
    from rliable import library as rly

    np.random.seed(BOOTSTRAP_SEED)
    return rly.get_interval_estimates(scores, func, reps=reps or REPS)


def mean_ci(values: np.ndarray) -> tuple[float, float, float]:
    """Mean over seeds and its 95 % bootstrap interval (rliable's stratified bootstrap, one task)."""
    values = np.asarray(values, dtype=float).reshape(-1, 1)
    if len(values) < 2:
        v = float(values.mean())
        return v, v, v
    point, interval = interval_estimates({"x": values}, lambda s: np.array([s.mean()]))
    return float(point["x"][0]), float(interval["x"][0, 0]), float(interval["x"][1, 0])


def curve_band(runs: list[Run], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Steps, mean and 95 % bootstrap band over seeds of a curve statistic, on the steps all runs share."""
    n = min(len(r["curve"]) for r in runs)
    steps = np.array([p["steps"] for p in runs[0]["curve"][:n]])
    y = np.array([[p.get(key, np.nan) for p in r["curve"][:n]] for r in runs])  # [seeds, points]
    if len(runs) < 2:
        return steps, y[0], y[0], y[0]
    point, interval = interval_estimates({"x": y[:, None, :]}, lambda s: s.mean(axis=(0, 1)), reps=2_000)
    return steps, point["x"], interval["x"][0], interval["x"][1]


def fmt(m: tuple[float, float, float], digits: int = 2) -> str:
    return f"{m[0]:.{digits}f} [{m[1]:.{digits}f}, {m[2]:.{digits}f}]"


def task_table(cells: dict[str, list[Run]], metric: str) -> list[str]:
    head = (f"| setting | seeds | return, train | return, test | {metric}, train | {metric}, test "
            "| curve mean (area under the curve) | train minutes (mean) | commits |")  # fmt: skip
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for label, runs in cells.items():
        cols = [label, str(len(runs))]
        for split in ("final_train", "final_test"):
            cols.append(fmt(mean_ci([r[split]["return_mean"] for r in runs])))
        for split in ("final_train", "final_test"):
            cols.append(fmt(mean_ci([r[split].get(metric, np.nan) for r in runs])))
        cols.append(fmt(mean_ci([np.mean([p["return_mean"] for p in r["curve"]]) for r in runs])))
        cols.append(f"{np.mean([r['train_seconds'] for r in runs]) / 60:.0f}")
        cols.append(", ".join(sorted({r["commit"] for r in runs})))
        lines.append("| " + " | ".join(cols) + " |")
    return lines


def steps_label(x: float, _pos: int) -> str:
    return f"{x / 1e6:g}M" if x >= 1e6 else f"{x / 1e3:g}k"


def plot_task(ax_return, ax_metric, cells: dict[str, list[Run]], metric: str, title: str) -> None:
    from matplotlib import colormaps
    from matplotlib.ticker import FuncFormatter

    # up to 20 distinct colours (the baselines plot has 11 algorithms; the default cycle repeats after 10)
    palette = colormaps["tab10" if len(cells) <= 10 else "tab20"].colors
    for i, (label, runs) in enumerate(cells.items()):
        if runs[0]["algo"] == "random":
            level = np.mean([r["final_train"]["return_mean"] for r in runs])
            ax_return.axhline(level, color="gray", linestyle="--", label="random policy")
            continue
        for ax, key in ((ax_return, "return_mean"), (ax_metric, metric)):
            x, mean, lo, hi = curve_band(runs, key)
            color = palette[i % len(palette)]
            ax.plot(x, mean, label=f"{label} ({len(runs)} seeds)", color=color)
            ax.fill_between(x, lo, hi, alpha=0.2, color=color)
    for ax, ylabel in ((ax_return, "greedy return"), (ax_metric, metric.removesuffix("_mean"))):
        ax.set_title(title)
        ax.xaxis.set_major_formatter(FuncFormatter(steps_label))
        ax.set_xlabel("env steps")
        ax.set_ylabel(f"{ylabel} (train contexts)")
        ax.grid(alpha=0.3)
    ax_return.legend(fontsize=7)


def borrow_random(groups: dict[str, dict[str, dict[str, list[Run]]]]) -> None:
    """Give each group's task the random-policy runs of that task from another group where it has none
    (the diagnostics and the pilot run no random cell of their own, and their plots need the floor)."""
    randoms = {task: cells["random"] for tasks in groups.values() for task, cells in tasks.items() if "random" in cells}
    for tasks in groups.values():
        for task, cells in tasks.items():
            if "random" not in cells and task in randoms:
                cells["random"] = randoms[task]


def compared_tasks(runs_by_task: dict[str, dict[str, list[Run]]], min_seeds: int) -> list[str]:
    """The tasks where every compared label has at least ``min_seeds`` runs (rliable needs as many per task)."""
    return [t for t, cells in runs_by_task.items() if all(len(cells.get(lbl, [])) >= min_seeds for lbl in COMPARED)]


def metric_tasks(runs_by_task: dict[str, dict[str, list[Run]]], min_seeds: int, split: str) -> list[str]:
    """The compared tasks whose success or win rate on ``split`` is above 0 in some compared run.

    A task where every run scores 0 ranks nothing: in the IQM it only pulls both algorithms toward 0,
    and in the probability of improvement its ties count 0.5, diluting the tasks that do separate them.
    """
    return [
        t for t in compared_tasks(runs_by_task, min_seeds)
        if any(r[split].get(r["metric"], 0.0) > 0 for lbl in COMPARED for r in runs_by_task[t][lbl])
    ]  # fmt: skip


def scores(
    runs_by_task: dict[str, dict[str, list[Run]]], split: str, kind: str, min_seeds: int
) -> dict[str, np.ndarray]:
    """``label -> [seeds, tasks]`` scores on the tasks where every compared label has ``min_seeds`` runs.

    ``kind="metric"``: the task's success or win rate, on the tasks where it is not 0 in every run
    on ``split`` (``metric_tasks``). ``kind="return"``: the return normalised per task by the random policy (0)
    and the best final return any run of that task reached (1); a run that ends below the random
    policy scores below 0, unclipped (the IQM trims such outliers, the probability of improvement ranks them).
    """
    everywhere = compared_tasks(runs_by_task, min_seeds)
    tasks = metric_tasks(runs_by_task, min_seeds, split) if kind == "metric" else everywhere
    # the seeds come from every compared task, so each row of the table takes the same seeds of a task
    seeds = min(len(runs_by_task[t][lbl]) for t in everywhere for lbl in COMPARED) if tasks else 0
    out: dict[str, np.ndarray] = {}
    for label in COMPARED:
        cols = []
        for t in tasks:
            runs = sorted(runs_by_task[t][label], key=lambda r: r["seed"])[:seeds]
            if kind == "metric":
                cols.append([r[split].get(r["metric"], np.nan) for r in runs])
                continue
            everyone = [r for lbl, rs in runs_by_task[t].items() if lbl != "random" for r in rs]
            best = max(r[split]["return_mean"] for r in everyone)
            floor = runs_by_task[t].get("random")
            low = np.mean([r[split]["return_mean"] for r in floor]) if floor else min(
                r[split]["return_mean"] for r in everyone)  # fmt: skip
            cols.append([(r[split]["return_mean"] - low) / max(best - low, 1e-9) for r in runs])
        out[label] = np.array(cols, dtype=float).T.reshape(seeds, len(tasks))
    return out


def aggregate_table(runs_by_task: dict[str, dict[str, list[Run]]], min_seeds: int) -> list[str]:
    """IQM and probability of improvement over the tasks where CAID and QMIX both have ``min_seeds`` runs."""
    from rliable import metrics

    tasks = compared_tasks(runs_by_task, min_seeds)
    waiting = [f"`{t}` ({', '.join(f'{lbl} {len(c.get(lbl, []))}' for lbl in COMPARED)})"
               for t, c in runs_by_task.items() if t not in tasks and all(lbl in c for lbl in COMPARED)]  # fmt: skip
    left_out = [f"Left out until both have {min_seeds} seeds: {', '.join(waiting)}.", ""] if waiting else []
    if not tasks:
        return [f"No task has {min_seeds} seeds of both CAID and QMIX yet.", "", *left_out]
    lines = [
        f"Tasks: {', '.join(f'`{t}`' for t in tasks)}; seeds per task: the fewest any of the two has.",
        "",
        *left_out,
        "| score | split | IQM, CAID | IQM, QMIX | P(CAID > QMIX) |",
        "|---|---|---|---|---|",
    ]
    for kind, name in (("metric", "success / win rate"), ("return", "normalised return")):
        for split in ("final_train", "final_test"):
            s = scores(runs_by_task, split, kind, min_seeds)
            if s[COMPARED[0]].shape[0] < 2 or s[COMPARED[0]].shape[1] == 0:
                continue
            point, interval = interval_estimates(
                s, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=REPS)  # fmt: skip
            pair = {"p": (s[COMPARED[0]], s[COMPARED[1]])}
            p_point, p_interval = interval_estimates(pair, metrics.probability_of_improvement)
            cells = [fmt((point[lbl][0], interval[lbl][0, 0], interval[lbl][1, 0])) for lbl in COMPARED]
            poi = fmt((float(p_point["p"]), float(p_interval["p"][0, 0]), float(p_interval["p"][1, 0])))
            lines.append(f"| {name} | {split.removeprefix('final_')} | {cells[0]} | {cells[1]} | {poi} |")
    zero = {split: [f"`{t}`" for t in tasks if t not in metric_tasks(runs_by_task, min_seeds, f"final_{split}")]
            for split in ("train", "test")}  # fmt: skip
    if any(zero.values()):
        left = "; ".join(f"{', '.join(ts)} on {split}" for split, ts in zero.items() if ts)
        lines += [
            "",
            f"The success / win rate rows leave out the tasks where every run scores 0 on that split ({left}): "
            "a constant score ranks nothing, and its ties would count 0.5 in the probability of improvement.",
        ]
    return lines


def calibration_table(runs_by_task: dict[str, dict[str, list[Run]]]) -> list[str]:
    # SMACv2's "test" win rate is PyMARL's greedy evaluation on the training distribution: our "train" split
    lines = ["| race | ours: QMIX at 1M, greedy, train contexts | seeds | SMACv2 QMIX at 1M | at 2M | at 10M "
             "| ours minus SMACv2 at 1M | ours on test contexts (OOD) |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for task, ref in SMACV2_QMIX.items():
        runs = runs_by_task.get(task, {}).get("QMIX", [])
        ref_cols = [f"{ref[b]:.2f}" for b in sorted(ref)]
        if not runs:
            lines.append(f"| {task.split('_')[0]} | not run yet | 0 | " + " | ".join(ref_cols) + " | | |")
            continue
        test = mean_ci([r["final_test"].get("battle_won_mean", np.nan) for r in runs])
        train = mean_ci([r["final_train"].get("battle_won_mean", np.nan) for r in runs])
        lines.append(f"| {task.split('_')[0]} | {fmt(train)} | {len(runs)} | " + " | ".join(ref_cols)
                     + f" | {train[0] - ref[1_000_000]:+.2f} | {fmt(test)} |")  # fmt: skip
    return lines


def progress_table(runs: list[Run], planned: int) -> list[str]:
    """Every cell of ``benchmarks/study.py`` with the seeds that have a result file, so a partial page says so."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("study", ROOT / "benchmarks" / "study.py")
    study = importlib.util.module_from_spec(spec)
    sys.modules["study"] = study  # its dataclasses look their module up there
    spec.loader.exec_module(study)  # type: ignore[union-attr]
    lines = ["| group | cell | setting | budget | seeds done | of |", "|---|---|---|---|---|---|"]
    for name, cell in study.CELLS.items():
        seeds = sorted(r["seed"] for r in runs if r["cell"] == name)
        want = {"pilot": 2, "diagnostics": 1}.get(cell.group, planned)
        done = ", ".join(map(str, seeds)) or "none"
        lines.append(f"| {cell.group} | `{name}` | {cell.label} | {cell.steps:,} | {done} | {want} |")
    return lines


def tsne_section(docs: Path) -> list[str]:
    """The paper's Fig. 6 as ``benchmarks/study_tsne.py`` left it (picture and measures), if it has run."""
    summary = docs / "results_tsne.json"
    if not summary.exists():
        return []
    t = json.loads(summary.read_text())
    agree = t["neighbour_agreement"]
    return [
        "## The paper's Fig. 6: what CAID's identities follow",
        "",
        f"`python benchmarks/study_tsne.py --model {Path(t['model']).parent.name}/final.zip`: {t['states']:,} "
        'states of greedy play on `"train"` contexts, coloured by the Lehmer code of the permutation the '
        "decoder assigns (greedy).",
        "",
        "![t-SNE of contextual and raw states](results_tsne.png)",
        "",
        "| measure | value | chance |",
        "|---|---|---|",
        f"| permutations used | {t['permutations_used']} (most common: {t['most_common_permutation_share']:.0%}) | |",
        *(f"| neighbour agreement, {k} | {v:.3f} | {t['chance_agreement']:.3f} |" for k, v in agree.items()),
        f"| identity follows body | {t['identity_follows_body']:.3f} | {t['identity_follows_body_chance']:.3f} |",
        f"| NMI(agent-to-body, agent-to-identity) | {t['nmi_agent_to_body_vs_agent_to_identity']:.3f} | 0 |",
        "",
    ]


def report(results: Path, docs: Path, planned: int = 3) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = load(results)
    if not runs:
        raise SystemExit(f"no result files in {results}: run benchmarks/study.py first")
    groups: dict[str, dict[str, dict[str, list[Run]]]] = defaultdict(lambda: defaultdict(dict))
    metrics_of: dict[str, str] = {}
    for r in runs:
        groups[r["group"]][r["task"]].setdefault(r["label"], []).append(r)
        metrics_of[r["task"]] = r["metric"]
    lines = [
        "# Results: the reproduction study",
        "",
        f"Written by `python benchmarks/study.py report` from the {len(runs)} result files in "
        f"`{os.path.relpath(results, ROOT)}` (one per run: curve, final evaluations, commit, budget, seed, "
        "settings, wall time); `python benchmarks/study.py run ...` trains the runs (its docstring says how). "
        "Every number is a mean over seeds with its 95 % stratified-bootstrap confidence interval in brackets "
        f"(`rliable`, {REPS:,} resamples); intervals over 3 seeds are wide and say so.",
        "",
        "- Table 2 defaults for every algorithm (8 envs, batch 128 episodes, one update per 8 episodes, "
        "epsilon 1.0 to 0.05 over 50,000 steps, TD(lambda 0.6), Adam 1e-3); CAID on QMIX.",
        '- Training on `"train"` contexts with `permute_agents=True` (which body or unit stands behind which '
        'agent name changes every episode). Curves: greedy return on `"train"` contexts, every 20,000 steps. '
        'Final: 100 new greedy episodes on `"train"` and 100 on `"test"` contexts (never sampled in training).',
        f"- Machine: {runs[0]['machine']}, two runs at a time, one torch thread each, at `nice 19`; "
        "train minutes are not a speed measurement.",
        "",
    ]
    lines += [
        "## Progress",
        "",
        f"Each cell's seeds with a result file (the study plans {planned} seeds a cell, "
        "the pilot 2); cells with none are not on this page yet.",
        "",
        *progress_table(runs, planned),
        "",
    ]
    borrow_random(groups)
    order = ("physics", "skirmish", "table1", "baselines", "pilot", "table1_pilot", "diagnostics")
    for group in sorted(groups, key=lambda g: order.index(g) if g in order else len(order)):
        tasks = groups[group]
        fig, axes = plt.subplots(2, len(tasks), figsize=(5.5 * len(tasks), 7), squeeze=False)
        for i, (task, cells) in enumerate(tasks.items()):
            plot_task(axes[0, i], axes[1, i], cells, metrics_of[task], task)
        fig.tight_layout()
        png = docs / f"results_{group}.png"
        fig.savefig(png, dpi=100)
        plt.close(fig)
        lines += [f"## {group.capitalize()}", "", f"![{group} learning curves]({png.name})", ""]
        for task, cells in tasks.items():
            budgets = sorted({r["budget"] for rs in cells.values() for r in rs if r["budget"]})
            env_id = next(iter(cells.values()))[0]["env_id"]
            budget = f"{', '.join(f'{b:,}' for b in budgets)} env steps" if budgets else "no trained run yet"
            lines += [f"### {task}", "", f"`{env_id}`, {budget}.", ""]
            lines += task_table(cells, metrics_of[task]) + [""]
    everything = {t: c for g, ts in groups.items() if g in ("physics", "skirmish") for t, c in ts.items()}
    lines += ["## Across tasks: CAID against QMIX", "", *aggregate_table(everything, planned), ""]
    lines += ["## Skirmish calibration against SMACv2", "", *calibration_table(everything), ""]
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from study_table1 import section  # the paper's numbers and the controllers' rows even before a run lands

    validation = ROOT / "benchmarks" / "results" / "cityflow_validation.json"
    lines += section(runs, validation, planned, mean_ci, interval_estimates)
    from study_crosscheck import section as crosscheck_section  # BenchMARL's runs, in their own result folder

    lines += crosscheck_section(ROOT / "benchmarks" / "results" / "benchmarl", docs, mean_ci)
    lines += tsne_section(docs)
    if NOTES.exists():
        lines += [NOTES.read_text()]
    (docs / "results.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {docs / 'results.md'} and its plots")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", type=Path, default=RESULTS)
    parser.add_argument("--docs", type=Path, default=ROOT / "docs")
    parser.add_argument("--planned-seeds", type=int, default=3, help="seeds the study plans per cell")
    args = parser.parse_args()
    report(args.results, args.docs, args.planned_seeds)


if __name__ == "__main__":
    main()
