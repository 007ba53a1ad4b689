"""Reference controllers: fixed-time timing, max-pressure's choice, and max-pressure beating fixed-time."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("libsumo")
pytest.importorskip("traci")

import cmarl_envs  # noqa: E402
from cmarl_envs.core.engine import episode_stats
from cmarl_envs.traffic import grid_v0  # noqa: E402
from cmarl_envs.traffic.baselines import FixedTimeController, MaxPressureController, RandomController  # noqa: E402

pytestmark = pytest.mark.sumo

CONGESTED = {"arrival_rate": 250.0, "heavy_share": 0.7, "left_turn": 0.1, "right_turn": 0.1, "switch_time": 0.5}


def _run(env, ctrl, seed=0, context=None):
    obs, infos = env.reset(seed=seed, options=None if context is None else {"context": context})
    greens = []
    while env.agents:
        actions = ctrl(obs, infos)
        for a, x in actions.items():
            assert infos[a]["action_mask"][x], "controllers only pick allowed actions"
        obs, _, _, _, infos = env.step(actions)
        greens.append(env.task.green.copy())
    return episode_stats(infos["agent_0"]), np.array(greens)


def test_fixed_time_cycles_every_green_time():
    env = cmarl_envs.make("traffic_grid3x4", max_cycles=60)
    _, greens = _run(env, FixedTimeController(env, green_time=30))
    # from the start (free to switch, 5 s counted): 5 more decisions on green 0, then 32 s of
    # green (7 decisions: 3 s yellow + 2 s, then 6 x 5 s) on each green
    signal = greens[:, 0]
    assert (signal[:5] == 0).all() and signal[5] == 1
    changes = np.flatnonzero(np.diff(signal)) + 1
    assert np.diff(changes).tolist() == [7] * (len(changes) - 1)
    assert (greens == greens[:, :1]).all(), "all signals in step"
    env.close()
    with pytest.raises(ValueError, match="min_green"):
        FixedTimeController(cmarl_envs.make("traffic_grid3x4", min_green=10), green_time=5)
    with pytest.raises(TypeError, match="traffic env"):
        MaxPressureController(cmarl_envs.make("balance"))


def test_max_pressure_picks_the_green_of_largest_pressure(custom_net):
    net, routes = custom_net
    env = grid_v0.parallel_env(net_file=net, route_file=routes, max_cycles=40)
    ctrl, task = MaxPressureController(env), env.task
    obs, infos = env.reset(seed=0)
    switched = 0
    for _ in range(40):
        pressure = task.green_pressure()
        api = task.sim.api if task.loaded else None
        if api is not None:  # the pressure from SUMO's own links and counts
            for i, s in enumerate(task.signals):
                links = [link[0] for link in api.trafficlight.getControlledLinks(s.id)]
                n = api.lane.getLastStepVehicleNumber
                for g, state in enumerate(s.greens):
                    want = sum(n(a) - n(b) for k, (a, b, _) in enumerate(links) if state[k] in "Gg")
                    assert pressure[i, g] == want
            assert np.isneginf(pressure[1, 3]), "B has 3 greens: the padded one never wins"
        masks = task.action_mask()[0]
        before = task.green.copy()
        actions = ctrl(obs, infos)
        chosen = np.array([actions[a] for a in env.possible_agents])[np.argsort(task.agent_to_entity[0])]
        for i in range(task.n_agents):
            allowed = np.flatnonzero(masks[i])
            if len(allowed) == 1:
                assert chosen[i] == before[i]
            else:
                assert pressure[i, chosen[i]] == pressure[i, allowed].max()
        switched += int((chosen != before).sum())
        obs, _, _, _, infos = env.step(actions)
    assert switched > 0
    env.close()


def test_random_controller_covers_every_allowed_green(custom_net):
    net, routes = custom_net
    env = grid_v0.parallel_env(net_file=net, route_file=routes, max_cycles=60, permute_agents=False)
    _, greens = _run(env, RandomController(env, seed=0))
    assert set(greens[:, 0]) == {0, 1, 2, 3} and set(greens[:, 1]) == {0, 1, 2}
    env.close()


def test_max_pressure_beats_fixed_time_on_a_congested_grid():
    results = {}
    for ctrl_class in (FixedTimeController, MaxPressureController):
        env = cmarl_envs.make("traffic_grid3x4", max_cycles=120)  # 600 s
        results[ctrl_class.__name__], _ = _run(env, ctrl_class(env), seed=0, context=CONGESTED)
        env.close()
    fixed, mp = results["FixedTimeController"], results["MaxPressureController"]
    assert fixed["finished_trips"] > 300 and mp["finished_trips"] > 300
    assert mp["mean_delay"] < 0.75 * fixed["mean_delay"], (mp, fixed)
    assert mp["mean_queue"] < fixed["mean_queue"] and mp["mean_travel_time"] < fixed["mean_travel_time"]
