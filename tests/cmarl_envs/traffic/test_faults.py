"""Faults surface as clear exceptions; 100 resets and a close leave no process or open file behind."""

from __future__ import annotations

import gc
import os
import signal

import numpy as np
import pytest

pytest.importorskip("libsumo")
pytest.importorskip("traci")

from sumo_procs import open_fds, sumo_children

import cmarl_envs  # noqa: E402
from cmarl_envs.traffic import _sumo, grid_v0  # noqa: E402
from cmarl_envs.traffic._sumo import SumoError, TeleportError  # noqa: E402

pytestmark = pytest.mark.sumo

JAM = {"arrival_rate": 250.0, "heavy_share": 0.5, "left_turn": 0.1, "right_turn": 0.1, "switch_time": 0.5}


@pytest.mark.parametrize("backend", ["auto", "traci"])
def test_a_corrupt_route_file_raises_a_clear_error(custom_net, tmp_path, backend):
    net, _ = custom_net
    bad = tmp_path / "bad.rou.xml"
    bad.write_text('<routes>\n    <vehicle id="x" route="nowhere" depart="0"/>\n</routes>\n')
    env = grid_v0.parallel_env(net_file=net, route_file=str(bad), backend=backend)
    env.reset(seed=0)
    before = sumo_children()
    with pytest.raises(SumoError, match=r"traffic env \(net .*n\.net\.xml, route file .*bad\.rou\.xml.*loading") as e:
        env.step({a: 0 for a in env.agents})
    assert "nowhere" in str(e.value), "SUMO's own message is kept"
    assert env.task.sim is None and sumo_children() <= before, "the failed simulation is closed"
    env.close()
    if backend == "auto":
        gc.collect()
        assert not _sumo.libsumo_in_use()


def test_a_dead_sumo_subprocess_raises_and_the_next_episode_recovers(custom_net):
    net, routes = custom_net
    env = grid_v0.parallel_env(net_file=net, route_file=routes, backend="traci", max_cycles=10)
    env.reset(seed=0)
    env.step({a: 0 for a in env.agents})
    os.kill(env.task.sim.proc.pid, signal.SIGKILL)
    with pytest.raises(SumoError, match=r"traci backend\): SUMO failed while stepping from t=5 s"):
        env.step({a: 0 for a in env.agents})
    with pytest.raises(SumoError, match=r"call reset\(\) first"):
        env.step({a: 0 for a in env.agents})
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: 0 for a in env.agents})
    assert env.task.sim.time == 5.0
    env.close()


@pytest.mark.parametrize("backend", ["auto", "traci"])
def test_teleports_raise_or_are_counted(backend):
    def run(**kw):
        env = cmarl_envs.make("traffic_grid3x4", max_cycles=60, backend=backend, time_to_teleport=10, **kw)
        env.reset(seed=0, options={"context": JAM})
        try:
            while env.agents:  # every light north-south: the east-west queues never move
                env.step({a: 0 for a in env.agents})
            return env.metrics()
        finally:
            env.close()

    with pytest.raises(TeleportError, match=r"vehicle\(s\) teleported between t=\d+ and t=\d+ s \(time_to_teleport=10"):
        run()
    stats = run(on_teleport="count")
    assert stats["teleports"] > 0
    off = cmarl_envs.make("traffic_grid3x4", max_cycles=30)
    off.reset(seed=0, options={"context": JAM})
    while off.agents:
        off.step({a: 0 for a in off.agents})
    assert off.metrics()["teleports"] == 0 and off.task.sim.teleports() == 0, "teleports are off by default"
    off.close()
    with pytest.raises(ValueError, match="time_to_teleport"):
        cmarl_envs.make("traffic_grid3x4", time_to_teleport=0)
    with pytest.raises(ValueError, match="on_teleport"):
        cmarl_envs.make("traffic_grid3x4", on_teleport="ignore")


@pytest.mark.parametrize(("backend", "resets"), [("auto", 100), ("traci", 30)])
def test_many_resets_and_a_close_leave_no_process_or_open_file(custom_net, backend, resets):
    net, routes = custom_net  # a small net: each episode's load is quick
    gc.collect()
    procs, fds = sumo_children(), open_fds()
    env = grid_v0.parallel_env(net_file=net, route_file=routes, max_cycles=4, backend=backend)
    rng = np.random.default_rng(0)
    for seed in range(resets):
        env.reset(seed=seed)
        for _ in range(int(rng.integers(1, 3))):
            env.step({a: 0 for a in env.agents})
    assert len(sumo_children() - procs) == (1 if env.task.sim.backend == "traci" else 0)
    env.close()
    gc.collect()
    assert sumo_children() <= procs
    assert open_fds() == fds


def test_a_sumo_that_does_not_start_raises_a_clear_error(custom_net, tmp_path, monkeypatch):
    net, routes = custom_net
    fake = tmp_path / "sumo"
    fake.write_text("#!/bin/sh\necho 'Error: this sumo is broken' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setattr(_sumo, "sumo_binary", lambda: str(fake))
    env = grid_v0.parallel_env(net_file=net, route_file=routes, backend="traci")
    env.reset(seed=0)
    fds = open_fds()
    with pytest.raises(SumoError, match=r"traci backend\): SUMO failed while loading .*this sumo is broken"):
        env.step({a: 0 for a in env.agents})
    assert open_fds() == fds and env.task.sim is None
    env.close()
