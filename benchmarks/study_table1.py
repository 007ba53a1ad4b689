"""The paper's Table 1 (issue 25) on ``docs/results.md``: the three CityFlow cities, beside the paper's numbers.

Rows: CAID, its three ablations, QMIX (the study's ``table1`` cells), and the fixed-time and
max-pressure controllers (``benchmarks/results/cityflow_validation.json``, one episode of the
recorded flow). Columns, per city, Table 1's three metrics as PyTSC defines them: the network
queue (halting vehicles on every lane), the speed delay (1 - mean lane speed over its limit) and
CityFlow's average travel time (s); every learner cell is the mean over seeds of the final greedy
evaluation with its 95 % bootstrap interval. Across the cities: the IQM of a queue score (the share
of the fixed-time controller's queue that a run removes: 0 at fixed time, 1 at an empty network) and
the probability that CAID improves on QMIX (rliable).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

Run = dict[str, Any]
CITIES = ("jinan_3x4", "hangzhou_4x4", "newyork_16x1")
NAMES = {"jinan_3x4": "Jinan", "hangzhou_4x4": "Hangzhou", "newyork_16x1": "New York"}
#: Table 1 of the paper (Section 5.3): queue, delay, travel time per city
PAPER = {
    "CAID": {"jinan_3x4": (463.39, 0.471, 329.28), "hangzhou_4x4": (146.50, 0.651, 336.52),
             "newyork_16x1": (479.48, 0.901, 369.05)},
    "CAID w/o CS": {"jinan_3x4": (476.52, 0.473, 326.86), "hangzhou_4x4": (155.79, 0.653, 340.00),
                    "newyork_16x1": (488.39, 0.908, 372.13)},
    "CAID w/o AI": {"jinan_3x4": (663.59, 0.498, 364.05), "hangzhou_4x4": (171.37, 0.659, 346.77),
                    "newyork_16x1": (480.41, 0.902, 368.38)},
    "CAID w/o ST": {"jinan_3x4": (490.70, 0.482, 332.34), "hangzhou_4x4": (150.11, 0.662, 330.65),
                    "newyork_16x1": (487.28, 0.903, 371.38)},
    "QMIX": {"jinan_3x4": (563.13, 0.507, 338.15), "hangzhou_4x4": (170.58, 0.660, 349.25),
             "newyork_16x1": (496.08, 0.902, 381.57)},
}  # fmt: skip
METRICS = (("network_queue_mean", 1), ("speed_delay_mean", 3), ("cityflow_travel_time_mean", 1))
CONTROLLERS = ("fixed-time", "max-pressure", "fixed-time (4 phases)", "max-pressure (4 phases)")
COMPARED = ("CAID", "QMIX")


def _cell(values: list[float], digits: int, mean_ci: Any) -> str:
    if not values:
        return "-"
    m = mean_ci(np.asarray(values, float))
    return f"{m[0]:.{digits}f} [{m[1]:.{digits}f}, {m[2]:.{digits}f}]" if len(values) > 1 else f"{m[0]:.{digits}f}"


def runs_by_city(runs: list[Run]) -> dict[str, dict[str, list[Run]]]:
    """``city -> label -> runs`` of the Table 1 cells."""
    out: dict[str, dict[str, list[Run]]] = {c: {} for c in CITIES}
    for r in runs:
        if r.get("group") == "table1" and r["task"] in out:
            out[r["task"]].setdefault(r["label"], []).append(r)
    return out


def table(runs: list[Run], validation: dict[str, Any], split: str, mean_ci: Any) -> list[str]:
    """Table 1: ours (mean [95 % CI] over seeds, ``split`` contexts) and the paper's, per city and metric."""
    cities = runs_by_city(runs)
    head = "| algorithm | seeds | " + " | ".join(
        f"{NAMES[c]} queue | {NAMES[c]} delay | {NAMES[c]} travel time" for c in CITIES
    ) + " |"  # fmt: skip
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for label in PAPER:
        seeds = [len(cities[c].get(label, [])) for c in CITIES]
        ours = []
        for c in CITIES:
            rs = cities[c].get(label, [])
            ours += [_cell([r[split].get(k, np.nan) for r in rs], d, mean_ci) for k, d in METRICS]
        paper = [f"{v:.{d}f}" for c in CITIES for v, d in zip(PAPER[label][c], (2, 3, 2))]  # as the paper prints
        lines.append(f"| {label} (ours) | {'/'.join(map(str, seeds))} | " + " | ".join(ours) + " |")
        lines.append(f"| {label} (paper) | 5 | " + " | ".join(paper) + " |")
    for which in CONTROLLERS:
        cols = []
        for c in CITIES:
            m = validation.get(c, {}).get(which)
            keys = ("network_queue", "speed_delay", "cityflow_travel_time")
            cols += ["-"] * 3 if m is None else [f"{m[k]:.{d}f}" for k, (_, d) in zip(keys, METRICS)]
        lines.append(f"| {which} (ours, recorded flow) | 1 | " + " | ".join(cols) + " |")
    return lines


def queue_scores(
    runs: list[Run], validation: dict[str, Any], split: str, min_seeds: int
) -> tuple[list[str], dict[str, np.ndarray]]:
    """``label -> [seeds, cities]`` of ``1 - queue / fixed-time queue`` on the cities where both compared labels
    have ``min_seeds`` runs and the fixed-time queue is known."""
    cities = runs_by_city(runs)
    usable = [
        c for c in CITIES
        if all(len(cities[c].get(lbl, [])) >= min_seeds for lbl in COMPARED) and "fixed-time" in validation.get(c, {})
    ]  # fmt: skip
    if not usable:
        return [], {}
    seeds = min(len(cities[c][lbl]) for c in usable for lbl in COMPARED)
    out = {}
    for label in COMPARED:
        cols = []
        for c in usable:
            base = validation[c]["fixed-time"]["network_queue"]
            rs = sorted(cities[c][label], key=lambda r: r["seed"])[:seeds]
            cols.append([1.0 - r[split]["network_queue_mean"] / base for r in rs])
        out[label] = np.array(cols, float).T
    return usable, out


def aggregate(runs: list[Run], validation: dict[str, Any], min_seeds: int, interval_estimates: Any) -> list[str]:
    """IQM of the queue score and P(CAID > QMIX) across the cities, per split."""
    from rliable import metrics

    lines = ["| split | cities | seeds | IQM, CAID | IQM, QMIX | P(CAID > QMIX) |", "|---|---|---|---|---|---|"]
    any_row = False
    for split in ("final_train", "final_test"):
        usable, s = queue_scores(runs, validation, split, min_seeds)
        if not usable:
            continue
        any_row = True
        point, interval = interval_estimates(s, lambda x: np.array([metrics.aggregate_iqm(x)]))
        p_point, p_interval = interval_estimates({"p": (s["CAID"], s["QMIX"])}, metrics.probability_of_improvement)
        iqm = [f"{point[k][0]:.2f} [{interval[k][0, 0]:.2f}, {interval[k][1, 0]:.2f}]" for k in COMPARED]
        poi = f"{float(p_point['p']):.2f} [{float(p_interval['p'][0, 0]):.2f}, {float(p_interval['p'][1, 0]):.2f}]"
        names = ", ".join(NAMES[c] for c in usable)
        lines.append(
            f"| {split.removeprefix('final_')} | {names} | {s['CAID'].shape[0]} | {iqm[0]} | {iqm[1]} | {poi} |"
        )
    if not any_row:
        return [f"No city has {min_seeds} seeds of both CAID and QMIX yet."]
    return lines


def section(runs: list[Run], validation_file: Path, min_seeds: int, mean_ci: Any, interval_estimates: Any) -> list[str]:
    """The Table 1 section of ``docs/results.md``."""
    validation = json.loads(validation_file.read_text()) if validation_file.exists() else {}
    lines = [
        "## Table 1: the paper's cities",
        "",
        'CAID, its three ablations (w/o AI: `identities="none"`; w/o ST: `identities="greedy"`; w/o CS: '
        "`contextual_state=False`) and QMIX on the CityFlow cities in SUMO (`docs/traffic.md`), beside the paper's "
        "Table 1 (PyTSC on CityFlow, 2M steps, 5 seeds). Queue: halting vehicles on every lane (PyTSC's `n_queued`); "
        "delay: 1 - mean lane speed over its limit (PyTSC's dimensionless `mean_delay`); travel time: CityFlow's "
        "average travel time, s. Lower is better in all three. Ours: the final greedy evaluation, mean over seeds "
        "[95 % bootstrap interval] over 80 episodes a split (ten 360-s slices of the hour on each of the 8 envs, "
        "PyTSC's episodes: `continuing=True, max_cycles=72`), queue and delay averaged over each episode's "
        "decisions (PyTSC logs them at its last step). The controllers' rows are one episode of the whole hour "
        "on the recorded flow (`benchmarks/cityflow_validation.py`), so they are not the same average. "
        "Seeds: Jinan/Hangzhou/New York.",
        "",
    ]
    for split, name in (("final_train", '"train"'), ("final_test", '"test"')):
        lines += [f"**On {name} contexts**", "", *table(runs, validation, split, mean_ci), ""]
    lines += [
        "**Across the cities: CAID against QMIX.** Score: the share of the fixed-time controller's network queue "
        "a run removes (1 - queue / fixed-time queue; higher is better).",
        "",
        *aggregate(runs, validation, min_seeds, interval_estimates),
        "",
    ]
    return lines
