"""``benchmarks/study_crosscheck.py``: BenchMARL's and our result files read alike, the skirmish verdict, the
parts without a run."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("rliable")
pytest.importorskip("matplotlib")


def load_module(name: str):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


@pytest.fixture(scope="module")
def modules():
    report = load_module("study_report")
    report.REPS = 200  # a small bootstrap: these tests check the rows, not the intervals
    return report, load_module("study_crosscheck")


def benchmarl_record(cell: str, seed: int, won: float, ret: float) -> dict:
    curve = [{"frames": f, "episodes": 32, "return": ret * f / 120_000, "battle_won": won * f / 120_000}
             for f in (60_000, 120_000, 120_000)]  # fmt: skip
    final = {s: {"episodes": 100, "return": ret, "battle_won": won} for s in ("train", "test")}
    return {"runner": "benchmarl", "cell": cell, "seed": seed, "group": "skirmish", "budget": 1_000_000,
            "curve": curve, "final": final}  # fmt: skip


def ours_record(seed: int, ret: float) -> dict:
    curve = [{"steps": s, "return_mean": ret * s / 300_000, "success_mean": 0.0} for s in (100_000, 300_000)]
    final = {"return_mean": ret, "success_mean": 0.0, "length_mean": 100.0}
    return {"cell": "balance__qmix_ours", "seed": seed, "group": "qmix", "algo": "QMIX", "budget": 300_000,
            "curve": curve, "final_train": final, "final_test": final}  # fmt: skip


def test_records_of_both_runners_land_in_their_parts(modules, tmp_path):
    report, crosscheck = modules
    results = tmp_path / "benchmarl"
    results.mkdir()
    for seed, won in enumerate((0.30, 0.34, 0.38)):  # mean 0.34 against SMACv2's 0.24: 10 points over
        rec = benchmarl_record("protoss_5_vs_5__mappo_benchmarl", seed, won, 8.0)
        (results / f"protoss_5_vs_5__mappo_benchmarl__s{seed}.json").write_text(json.dumps(rec))
    rec = benchmarl_record("zerg_5_vs_5__mappo_benchmarl", 0, 0.60, 9.0)  # 41 points over SMACv2's 0.19
    (results / "zerg_5_vs_5__mappo_benchmarl__s0.json").write_text(json.dumps(rec))
    (results / "balance__qmix_ours__s0.json").write_text(json.dumps(ours_record(0, 40.0)))
    smoke = {**ours_record(1, 99.0), "budget": 1_200}  # a smoke run: left out, and said so
    (results / "balance__qmix_ours__s1.json").write_text(json.dumps(smoke))
    lines = crosscheck.section(results, tmp_path, report.mean_ci)
    text = "\n".join(lines)
    assert (tmp_path / "results_crosscheck.png").exists()
    assert "| `protoss_5_vs_5__mappo_benchmarl` |" in text and "| 3 of 3 (0, 1, 2) |" in text
    protoss = next(ln for ln in lines if ln.startswith("| protoss_5_vs_5 |"))
    assert "| 3 | 0.34 [" in protoss and "| 0.24 | +0.10 | yes |" in protoss
    zerg = next(ln for ln in lines if ln.startswith("| zerg_5_vs_5 |"))
    assert "| 1 | 0.60 | 0.60 | 0.19 | +0.41 | no |" in zerg
    ours = next(ln for ln in lines if ln.startswith("| QMIX, ours (Table 2) |"))
    # final 40 on both splits, last evaluation 40, curve mean of 13.33 and 40
    assert ours == "| QMIX, ours (Table 2) | 1 | 40.00 | 40.00 | 40.00 | 26.67 |"
    assert "No run of this part has landed yet." in text  # fidelity
    assert "another budget than their cell's: `balance__qmix_ours__s1.json`." in text


def test_a_repeated_final_point_counts_once(modules):
    _, crosscheck = modules
    run = crosscheck.normalise(benchmarl_record("terran_5_vs_5__mappo_benchmarl", 0, 0.5, 10.0))
    assert [x for x, _ in run["curve"]] == [60_000, 120_000]


def test_no_result_file_says_so(modules, tmp_path):
    report, crosscheck = modules
    lines = crosscheck.section(tmp_path / "absent", tmp_path, report.mean_ci)
    assert lines[-2].startswith("No cross-check run has landed yet")
    assert not (tmp_path / "results_crosscheck.png").exists()
