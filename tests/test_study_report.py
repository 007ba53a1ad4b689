"""``benchmarks/study_report.py``: which tasks enter the across-task table (rliable needs as many seeds per task),
where the plots take their random-policy line."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("rliable")


@pytest.fixture(scope="module")
def report():
    spec = importlib.util.spec_from_file_location("study_report", ROOT / "benchmarks" / "study_report.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["study_report"] = module
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    module.REPS = 200  # a small bootstrap: the test checks the selection, not the intervals
    return module


def run(label: str, seed: int, ret: float) -> dict:
    final = {"return_mean": ret, "success_mean": 0.0}
    return {"label": label, "seed": seed, "metric": "success_mean", "final_train": final, "final_test": final}


def tasks_of(seeds: dict[str, tuple[int, int]]) -> dict:
    """``task -> (CAID seeds, QMIX seeds)`` as runs, with a random-policy floor of 0."""
    out = {}
    for task, (n_caid, n_qmix) in seeds.items():
        out[task] = {"random": [run("random", 0, 0.0)]}
        if n_caid:
            out[task]["CAID"] = [run("CAID", s, 20.0 + s) for s in range(n_caid)]
        if n_qmix:
            out[task]["QMIX"] = [run("QMIX", s, 9.0 + s) for s in range(n_qmix)]
    return out


def test_a_task_short_of_seeds_is_left_out_not_cutting_the_others(report):
    by_task = tasks_of({"balance": (3, 3), "protoss": (1, 1), "zerg": (0, 2)})
    assert report.compared_tasks(by_task, 3) == ["balance"]
    s = report.scores(by_task, "final_train", "return", 3)
    assert s["CAID"].shape == s["QMIX"].shape == (3, 1)  # balance's three seeds, not protoss's one
    lines = report.aggregate_table(by_task, 3)
    assert lines[0].startswith("Tasks: `balance`;")
    assert any("Left out until both have 3 seeds: `protoss` (CAID 1, QMIX 1)." in line for line in lines)
    assert not any("zerg" in line for line in lines)  # no CAID planned or run there: not "waiting"
    rows = [line for line in lines if line.startswith("| normalised return |")]
    assert len(rows) == 2 and rows[0].endswith("| 1.00 [1.00, 1.00] |")  # CAID 20-22, QMIX 9-11: every pair wins


def test_no_task_with_enough_seeds_says_so(report):
    lines = report.aggregate_table(tasks_of({"balance": (2, 3)}), 3)
    assert lines[0] == "No task has 3 seeds of both CAID and QMIX yet."
    assert "`balance` (CAID 2, QMIX 3)" in lines[2]


def test_a_group_without_a_random_cell_borrows_its_tasks(report):
    floor = [run("random", s, -576.0) for s in range(3)]
    groups = {"physics": {"passage": {"QMIX": [run("QMIX", 2, -2e4)], "random": floor}},
              "diagnostics": {"passage": {"QMIX(schedule)": [run("QMIX(schedule)", 0, -186.0)]},
                              "skirmish_only": {"QMIX": [run("QMIX", 0, 1.0)]}}}  # fmt: skip
    report.borrow_random(groups)
    assert groups["diagnostics"]["passage"]["random"] is floor
    assert "random" not in groups["diagnostics"]["skirmish_only"]  # no random runs of that task anywhere
    assert list(groups["physics"]["passage"]) == ["QMIX", "random"]


def test_a_task_where_every_run_scores_zero_leaves_the_win_rate_rows(report):
    by_task = tasks_of({"balance": (3, 3), "protoss": (3, 3)})
    for label, rate in (("CAID", 0.4), ("QMIX", 0.2)):
        for r in by_task["protoss"][label]:
            r["final_train"] = r["final_test"] = {"return_mean": r["final_train"]["return_mean"], "success_mean": rate}
    by_task["balance"]["QMIX"][0]["final_test"] = {"return_mean": 9.0, "success_mean": 0.01}  # one test success
    assert report.metric_tasks(by_task, 3, "final_train") == ["protoss"]
    assert report.metric_tasks(by_task, 3, "final_test") == ["balance", "protoss"]
    assert report.scores(by_task, "final_train", "metric", 3)["CAID"].shape == (3, 1)  # balance's zeros: no column
    assert report.scores(by_task, "final_test", "metric", 3)["CAID"].shape == (3, 2)
    assert report.scores(by_task, "final_train", "return", 3)["CAID"].shape == (3, 2)
    by_task["protoss"]["CAID"].append(run("CAID", 3, 23.0))
    by_task["protoss"]["QMIX"].append(run("QMIX", 3, 12.0))
    by_task["protoss"]["CAID"][-1]["final_train"]["success_mean"] = 0.9
    # a fourth protoss seed does not enter the row that counts protoss alone: balance has 3
    assert report.scores(by_task, "final_train", "metric", 3)["CAID"].shape == (3, 1)
    lines = report.aggregate_table(by_task, 3)
    rows = [line for line in lines if line.startswith("| success / win rate |")]
    assert len(rows) == 2 and rows[0].endswith("| 1.00 [1.00, 1.00] |")  # 0.4 against 0.2 in every pair
    assert any(line.startswith("The success / win rate rows leave out the tasks where every run scores 0 on that "
                               "split (`balance` on train):") for line in lines)  # fmt: skip


def test_a_curve_point_repeated_at_the_budget_counts_once(report, tmp_path):
    curve = [{"steps": 0, "return_mean": 0.0}, {"steps": 10, "return_mean": 3.0}, {"steps": 10, "return_mean": 6.0}]
    (tmp_path / "a.json").write_text(json.dumps({**run("QMIX", 0, 6.0), "curve": curve}))
    (loaded,) = report.load(tmp_path)
    assert loaded["curve"] == [{"steps": 0, "return_mean": 0.0}, {"steps": 10, "return_mean": 6.0}]


def test_the_intervals_are_the_same_on_every_rebuild(report):
    by_task = tasks_of({"balance": (3, 3), "protoss": (3, 3)})
    for r in by_task["protoss"]["QMIX"][:2]:
        r["final_train"] = {"return_mean": 30.0, "success_mean": 0.0}  # QMIX above CAID in two seeds: a spread
    first = report.aggregate_table(by_task, 3)
    report.np.random.seed(123)  # whatever state the global generator is left in
    assert report.aggregate_table(by_task, 3) == first
    assert report.mean_ci([1.0, 2.0, 7.0]) == report.mean_ci([1.0, 2.0, 7.0])


@pytest.fixture(scope="module")
def table1():
    spec = importlib.util.spec_from_file_location("study_table1", ROOT / "benchmarks" / "study_table1.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def city_run(city: str, label: str, seed: int, queue: float) -> dict:
    final = {"return_mean": -queue, "network_queue_mean": queue, "speed_delay_mean": 0.5,
             "cityflow_travel_time_mean": 300.0 + queue}  # fmt: skip
    return {"group": "table1", "task": city, "label": label, "seed": seed, "metric": "network_queue_mean",
            "final_train": final, "final_test": dict(final)}  # fmt: skip


def test_table1_rows_paper_beside_ours_and_controllers(report, table1):
    runs = [city_run("jinan_3x4", "CAID", s, 100.0 + s) for s in range(3)]
    runs += [city_run("jinan_3x4", "QMIX", s, 200.0 + s) for s in range(2)]
    validation = {"jinan_3x4": {"fixed-time": {"network_queue": 400.0, "speed_delay": 0.6,
                                               "cityflow_travel_time": 460.0}}}  # fmt: skip
    lines = table1.table(runs, validation, "final_train", report.mean_ci)
    caid = next(line for line in lines if line.startswith("| CAID (ours) |"))
    assert "| 3/0/0 |" in caid and "101.0 [" in caid  # Jinan's three seeds, none elsewhere yet
    assert next(line for line in lines if line.startswith("| CAID (paper) |")).split(" | ")[2] == "463.39"
    assert "| 400.0 | 0.600 | 460.0 |" in next(line for line in lines if line.startswith("| fixed-time (ours"))
    # QMIX has 2 seeds: no city enters the across-city table at 3
    assert table1.aggregate(runs, validation, 3, report.interval_estimates)[0].startswith("No city has 3 seeds")
    runs += [city_run("jinan_3x4", "QMIX", 2, 202.0)]
    usable, s = table1.queue_scores(runs, validation, "final_train", 3)
    assert usable == ["jinan_3x4"] and s["CAID"][:, 0] == pytest.approx([0.75, 0.7475, 0.745])
    rows = table1.aggregate(runs, validation, 3, report.interval_estimates)
    assert rows[2].startswith("| train | Jinan | 3 |") and rows[2].endswith("| 1.00 [1.00, 1.00] |")
