"""BenchMARL's cross-checks (issue 26) on ``docs/results.md``: tables and curves from their result files.

Reads ``benchmarks/results/benchmarl/*.json``, written by ``benchmarks/benchmarl_crosscheck.py``: BenchMARL's
records (``"runner": "benchmarl"``: a curve of greedy evaluations by frames, the final greedy evaluation on
our ``"train"`` and ``"test"`` contexts) and our QMIX's (``caid_algo.experiment``'s format: a curve by steps,
``final_train``/``final_test``). Both count env steps summed over the envs, so their x axes agree. Three
parts: QMIX, ours against BenchMARL's; MAPPO on our balance against VMAS's; MAPPO's skirmish win rates
against SMACv2's. A part without a result file says so.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from crosscheck_cells import CELLS, LABELS, SMACV2_MAPPO

Run = dict[str, Any]
PLANNED_SEEDS = 3
WITHIN = 0.15  # the issue's calibration bar: every race within 15 points of SMACv2's MAPPO
GROUPS = (
    ("qmix", "QMIX on our balance: ours against BenchMARL's"),
    ("fidelity", "MAPPO on our balance against VMAS's (env fidelity)"),
    ("skirmish", "MAPPO on our skirmish against SMACv2's figures"),
)


def normalise(record: Run) -> Run:
    """One run as ``{cell, seed, group, curve: [(steps, {stat: value})], final: {split: {stat: value}}}``."""
    if record.get("runner") == "benchmarl":
        curve = [(int(p["frames"]), {k: v for k, v in p.items() if k != "frames"}) for p in record.get("curve", [])]
        final = record.get("final", {})
    else:  # ours: caid_algo.experiment's record, statistics named <stat>_mean
        curve = [(int(p["steps"]), _unmean(p)) for p in record.get("curve", [])]
        final = {s: _unmean(record[f"final_{s}"]) for s in ("train", "test") if record.get(f"final_{s}")}
    curve = sorted({x: (x, stats) for x, stats in curve}.values(), key=lambda p: p[0])  # a repeated point once
    return {"cell": record["cell"], "seed": int(record["seed"]), "group": record["group"], "curve": curve,
            "final": final, "budget": record.get("budget")}  # fmt: skip


def _unmean(stats: dict[str, Any]) -> dict[str, Any]:
    return {k.removesuffix("_mean"): v for k, v in stats.items() if k != "steps"}


def load(results: Path) -> tuple[dict[str, list[Run]], list[str]]:
    """``cell -> runs`` (sorted by seed) of the cross-check result files under ``results`` trained at their
    cell's budget, and the names of the files left out (another budget: a smoke run)."""
    out: dict[str, list[Run]] = {}
    other: list[str] = []
    for path in sorted(results.glob("*.json")):
        run = normalise(json.loads(path.read_text()))
        if run["cell"] not in CELLS:
            continue
        if run["budget"] != CELLS[run["cell"]].budget:
            other.append(path.name)
            continue
        out.setdefault(run["cell"], []).append(run)
    return {c: sorted(rs, key=lambda r: r["seed"]) for c, rs in out.items()}, other


def _cell(values: list[float], mean_ci: Any, digits: int = 2) -> str:
    values = [v for v in values if v is not None and np.isfinite(v)]
    if not values:
        return "-"
    m = mean_ci(np.asarray(values, float))
    return f"{m[0]:.{digits}f} [{m[1]:.{digits}f}, {m[2]:.{digits}f}]" if len(values) > 1 else f"{m[0]:.{digits}f}"


def _curve_mean(run: Run, stat: str) -> float:
    ys = [s.get(stat) for _, s in run["curve"] if s.get(stat) is not None]
    return float(np.mean(ys)) if ys else float("nan")


def _last(run: Run, stat: str) -> float:
    ys = [s.get(stat) for _, s in run["curve"] if s.get(stat) is not None]
    return float(ys[-1]) if ys else float("nan")


def progress(cells: dict[str, list[Run]]) -> list[str]:
    lines = ["| cell | setting | task | budget (env steps) | seeds landed |", "|---|---|---|---|---|"]
    for name, cell in CELLS.items():
        seeds = [r["seed"] for r in cells.get(name, [])]
        landed = f"{len(seeds)} of {PLANNED_SEEDS}" + (f" ({', '.join(map(str, seeds))})" if seeds else "")
        lines.append(f"| `{name}` | {LABELS[name]} | `{cell.task}` | {cell.budget:,} | {landed} |")
    return lines


def returns_table(cells: dict[str, list[Run]], group: str, mean_ci: Any) -> list[str]:
    """Final greedy return on each split (our tasks), the last evaluation and the curve's mean, per setting."""
    head = "| setting | seeds | return, train | return, test | last evaluation | curve mean (area under the curve) |"
    lines = [head, "|---|---|---|---|---|---|"]
    for name, cell in CELLS.items():
        if cell.group != group or name not in cells:
            continue
        rs = cells[name]
        final = [_cell([r["final"].get(s, {}).get("return") for r in rs], mean_ci) for s in ("train", "test")]
        lines.append(
            f"| {LABELS[name]} | {len(rs)} | {final[0]} | {final[1]} | "
            f"{_cell([_last(r, 'return') for r in rs], mean_ci)} | "
            f"{_cell([_curve_mean(r, 'return') for r in rs], mean_ci)} |"
        )
    return lines


def skirmish_table(cells: dict[str, list[Run]], mean_ci: Any) -> list[str]:
    """MAPPO's final greedy win rate per race beside SMACv2's MAPPO at 1M steps, and the 15-point verdict."""
    lines = [
        "| race | seeds | win rate, train | win rate, test | SMACv2 MAPPO at 1M | ours - SMACv2 (train) "
        "| within 15 points |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, cell in CELLS.items():
        if cell.group != "skirmish" or name not in cells:
            continue
        task = cell.task.split("/")[-1]
        rs = cells[name]
        wins = {s: [r["final"].get(s, {}).get("battle_won") for r in rs] for s in ("train", "test")}
        train = [w for w in wins["train"] if w is not None]
        ref = SMACV2_MAPPO[task]
        gap = float(np.mean(train)) - ref if train else float("nan")
        verdict = "-" if not train else ("yes" if abs(gap) <= WITHIN else "no")
        lines.append(
            f"| {task} | {len(rs)} | {_cell(wins['train'], mean_ci)} | {_cell(wins['test'], mean_ci)} | "
            f"{ref:.2f} | {gap:+.2f} | {verdict} |"
        )
    return lines


def plot(cells: dict[str, list[Run]], png: Path) -> None:
    """One panel per group: each setting's mean curve over seeds, its seeds thin (return; skirmish: win rate)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(GROUPS), figsize=(5.5 * len(GROUPS), 3.8), squeeze=False)
    for ax, (group, title) in zip(axes[0], GROUPS):
        stat = "battle_won" if group == "skirmish" else "return"
        for k, name in enumerate(n for n, c in CELLS.items() if c.group == group):
            rs = [r for r in cells.get(name, []) if r["curve"]]
            if not rs:
                continue
            color = f"C{k}"
            n = min(len(r["curve"]) for r in rs)
            x = np.array([p[0] for p in rs[0]["curve"][:n]])
            y = np.array([[p[1].get(stat, np.nan) for p in r["curve"][:n]] for r in rs], float)
            for row in y:
                ax.plot(x, row, color=color, lw=0.6, alpha=0.35)
            ax.plot(x, np.nanmean(y, axis=0), color=color, lw=1.8, label=f"{LABELS[name]} ({len(rs)})")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("env steps")
        ax.set_ylabel("greedy win rate" if stat == "battle_won" else "greedy return")
        if ax.lines:
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def section(results: Path, docs: Path, mean_ci: Any) -> list[str]:
    """The cross-check section of ``docs/results.md`` (and its plot, when a run has landed)."""
    cells, other = load(results) if results.exists() else ({}, [])
    lines = [
        "## BenchMARL cross-checks (issue 26)",
        "",
        "BenchMARL 1.5.2's algorithms on our tasks through `cmarl_envs.benchmarl` (`python "
        "benchmarks/benchmarl_crosscheck.py run --group ...`; result files in `benchmarks/results/benchmarl/`). "
        'QMIX on `balance` (permuted agents, `"train"` contexts, 300k steps): ours with Table 2, BenchMARL\'s with '
        "its defaults and with Table 2 where it has the knob (BenchMARL's agent is an MLP where ours is a GRU, "
        "its target TD(0) where ours is TD(lambda)). MAPPO (BenchMARL's defaults, 1M steps) on our `balance` and "
        "on VMAS's: the same algorithm on both engines, so that a gap is the env's. MAPPO on our 5-vs-5 "
        "skirmishes at 1M steps beside SMACv2's MAPPO (the bar: within 15 points, as for QMIX). Returns are "
        "greedy, the team's, summed over an episode; `balance`'s 100-step episodes rarely reach its goal "
        "(`benchmarks/balance_reach.py`: 7 of 81 train contexts can), so its success rate is not reported here.",
        "",
        *progress(cells),
        "",
    ]
    if other:
        lines += [f"Left out, trained at another budget than their cell's: {', '.join(f'`{n}`' for n in other)}.", ""]
    if not cells:
        return lines + ["No cross-check run has landed yet: the Table 1 runs hold both cores.", ""]
    png = docs / "results_crosscheck.png"
    plot(cells, png)
    lines += [f"![cross-check learning curves]({png.name})", ""]
    for group, title in GROUPS:
        lines += [f"### {title}", ""]
        if not any(CELLS[c].group == group for c in cells):
            lines += ["No run of this part has landed yet.", ""]
            continue
        lines += skirmish_table(cells, mean_ci) if group == "skirmish" else returns_table(cells, group, mean_ci)
        lines += [""]
    return lines
