"""Issue 12 (env side), traffic: a corrupt net is a SumoError (not a segfault); step after close raises.

A net whose lane shapes are corrupt used to kill the process inside ``libsumo.start`` (exit
139). The files are now loaded first by a ``sumo`` subprocess; the libsumo case runs in a
child process so that a regression fails this test instead of killing the test run. The few
hypothesis cases reuse one env (SUMO is slow, and libsumo holds one simulation per process).
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import textwrap
from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("libsumo")

import cmarl_envs  # noqa: E402
from cmarl_envs.core.checks import is_integer  # noqa: E402
from cmarl_envs.traffic import _sumo, grid_v0  # noqa: E402
from cmarl_envs.traffic._sumo import SumoError  # noqa: E402

pytestmark = pytest.mark.sumo
CASES: Counter[str] = Counter()
FEW = settings(max_examples=15, derandomize=True, deadline=None, database=None)


@pytest.fixture(scope="module")
def corrupt_net(tmp_path_factory):
    """``(net_file, route_file)``: the generated 3x4 grid with every lane's shape made unreadable."""
    env = cmarl_envs.make("traffic_grid3x4")
    good, routes = env.task.network.net_file, env.task.route_file
    env.close()
    text = open(good).read()
    bad = re.sub(r'(<lane [^>]*?shape=")[^"]*"', r'\g<1>198.40,"', text)
    assert bad != text
    path = tmp_path_factory.mktemp("corrupt") / "corrupt.net.xml"
    path.write_text(bad)
    return str(path), routes


@pytest.mark.parametrize("backend", ["libsumo", "traci"])
def test_a_corrupt_net_is_a_sumo_error_on_both_backends(corrupt_net, backend):
    net, routes = corrupt_net
    script = textwrap.dedent(f"""
        from cmarl_envs.traffic import grid_v0
        from cmarl_envs.traffic._sumo import SumoError, libsumo_in_use
        env = grid_v0.parallel_env(net_file={net!r}, route_file={routes!r}, backend={backend!r})
        for attempt in range(2):
            env.reset(seed=attempt)
            try:
                env.step({{a: 0 for a in env.agents}})
            except SumoError as e:
                print("SumoError:", e)
        assert not libsumo_in_use()
        env.close()
        print("survived")
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f"exit {done.returncode}: {done.stderr[-2000:]}"
    errors = [line for line in done.stdout.splitlines() if line.startswith("SumoError:")]
    assert len(errors) == 2 and "survived" in done.stdout
    assert f"SUMO cannot load the net file {net!r}" in errors[0] and "loading the episode" in errors[0]
    assert "Attribute 'shape' in definition of lane" in errors[0], "SUMO's own message is kept"
    assert f"{backend} backend" in errors[0]


def test_the_check_is_cached_per_file_content(corrupt_net, monkeypatch, tmp_path):
    net, routes = corrupt_net
    runs = []
    complaint = _sumo._sumo_complaint
    monkeypatch.setattr(_sumo, "_sumo_complaint", lambda *a: runs.append(a) or complaint(*a))
    env = grid_v0.parallel_env(net_file=net, route_file=routes, backend="traci")
    for seed in range(3):
        env.reset(seed=seed)
        with pytest.raises(SumoError, match="SUMO cannot load the net file"):
            env.step({a: 0 for a in env.agents})
    env.close()
    assert len(runs) <= 1, "one sumo run for the net, whatever the number of resets"
    copy = tmp_path / "same.net.xml"
    copy.write_text(open(net).read())  # the same content under another name: no new run
    runs.clear()
    with pytest.raises(SumoError, match="same.net.xml"):
        _sumo.check_inputs(str(copy), routes)
    assert runs == []
    bad_routes = tmp_path / "bad.rou.xml"
    bad_routes.write_text('<routes>\n    <vehicle id="x" route="nowhere" depart="0"/>\n</routes>\n')
    good_net = cmarl_envs.make("traffic_grid3x4").task.network.net_file
    with pytest.raises(SumoError, match=r"SUMO cannot load the route file .*bad\.rou\.xml.*nowhere"):
        _sumo.check_inputs(good_net, str(bad_routes))
    _sumo.check_inputs(good_net, routes)  # a good pair passes


def test_step_after_close_raises_and_does_not_restart_sumo():
    env = cmarl_envs.make("traffic_grid3x4", max_cycles=5)
    env.reset(seed=0)
    env.step({a: 0 for a in env.agents})
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.step({a: 0 for a in env.agents})
    assert env.task.sim is None or not env.task.sim.started, "SUMO was not started again"
    with pytest.raises(RuntimeError, match="closed"):
        env.reset(seed=0)


def test_the_issue_cases_of_traffic_arguments():
    for kwargs, error in (
        ({"delta_time": "5"}, TypeError),
        ({"delta_time": True}, TypeError),
        ({"rows": 2.5}, TypeError),
        ({"lanes": "2"}, TypeError),
        ({"time_to_teleport": "10"}, TypeError),
        ({"begin_time": None}, TypeError),
        ({"max_cycles": 2.7}, TypeError),
        ({"permute_agents": "no"}, TypeError),
        ({"continuous_actions": "no"}, TypeError),
    ):
        with pytest.raises(error, match=next(iter(kwargs))):
            cmarl_envs.make("traffic_grid4x4", **kwargs)


@pytest.fixture(scope="module")
def traffic_env():
    env = cmarl_envs.make("traffic_grid3x4", max_cycles=1000)
    _, infos = env.reset(seed=0)
    yield env, infos
    env.close()


@FEW
@given(action=st.one_of(st.integers(-2, 6), st.sampled_from([2**63, 1.0, "1", None, True, np.int64(1)])))
def test_traffic_actions_and_seeds_are_checked(traffic_env, action):
    CASES["traffic step"] += 1
    env, infos = traffic_env
    steps, time = env.num_steps, env.task.time
    actions = {a: 0 for a in env.agents}
    actions["agent_1"] = action
    try:
        env.step(actions)
    except ValueError as e:
        assert "agent_1" in str(e)
        assert (env.num_steps, env.task.time) == (steps, time), "a refused step ran no simulation"
        return
    assert is_integer(action) and infos["agent_1"]["action_mask"][action]
    assert env.num_steps == steps + 1


@FEW
@given(seed=st.one_of(st.integers(0, 3), st.sampled_from([1.9, "1", True, -1, np.int64(2)])))
def test_traffic_reset_seeds_are_checked(traffic_env, seed):
    CASES["traffic reset"] += 1
    env, _ = traffic_env
    before = env.context
    try:
        env.reset(seed=seed)
    except (TypeError, ValueError) as e:
        assert "seed" in str(e) and env.context == before
        return
    assert is_integer(seed)


NUMBERS = st.sampled_from(
    [math.inf, -math.inf, math.nan, np.float64("nan"), 2**70, 10**12, -1, 0, 2.5, 5.0, np.int64(5), 3, "5", None]
)


@pytest.fixture(scope="module")
def grid_files():
    """``(net_file, route_file)`` of the generated 3x4 grid (the route file: its route definitions)."""
    env = cmarl_envs.make("traffic_grid3x4")
    files = env.task.network.net_file, env.task.route_file
    env.close()
    return files


@FEW
@given(key=st.sampled_from(["begin_time", "delta_time", "min_green", "yellow_time", "max_cycles"]), value=NUMBERS)
def test_traffic_numbers_are_checked_and_named(grid_files, key, value):
    """Issue 28: inf, NaN and sizes beyond SUMO's clock are our error naming the argument."""
    CASES["traffic numbers"] += 1
    kwargs = {"route_file": grid_files[1]} if key == "begin_time" else {}  # begin_time is for a route file
    try:
        env = cmarl_envs.make("traffic_grid3x4", **kwargs, **{key: value})
    except (TypeError, ValueError) as e:
        assert str(e).startswith(key) or f"{key}=" in str(e), str(e)
        return
    env.close()
    assert is_integer(value) or float(value).is_integer()


@FEW
@given(key=st.sampled_from(["net_file", "route_file"]), value=st.sampled_from([123, b"x.net.xml", 1.5, ["x"], {}]))
def test_traffic_paths_are_checked_and_named(grid_files, key, value):
    """Issue 28: a path that is no str (nor an os.PathLike of one) is a TypeError naming the argument."""
    CASES["traffic paths"] += 1
    net, routes = grid_files
    with pytest.raises(TypeError, match=rf"^{key} must be a path"):
        cmarl_envs.make("traffic_net", **{"net_file": net, "route_file": routes, key: value})


def test_zz_case_count():
    """Prints how many cases the property tests generated (run with ``-s`` to see it)."""
    print(f"\nhypothesis cases generated (traffic): {sum(CASES.values())} {dict(sorted(CASES.items()))}")
