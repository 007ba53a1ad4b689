"""Bring-your-own network and route file; links and outgoing lanes; the named rewards."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("libsumo")
pytest.importorskip("traci")

import cmarl_envs  # noqa: E402
from cmarl_envs.core.engine import episode_stats
from cmarl_envs.traffic import grid_v0  # noqa: E402
from cmarl_envs.traffic.grid import VEHICLE_SPACE  # noqa: E402

pytestmark = pytest.mark.sumo


def test_custom_net_signals_links_and_padded_greens(custom_net):
    net, routes = custom_net
    env = grid_v0.parallel_env(net_file=net, route_file=routes, permute_agents=False, max_cycles=20)
    task = env.task
    assert env.metadata["name"] == "traffic_net_v0" and task.tls_ids == ["A", "B"]
    assert task.n_greens.tolist() == [4, 3] and env.n_actions == 4
    L = max(len(s.lanes) for s in task.signals)
    assert env.obs_dim == 4 + 1 + 2 * L
    obs, infos = env.reset(seed=0)
    assert infos["agent_1"]["action_mask"].tolist() == [1, 1, 1, 0], "B's missing fourth green is masked"
    with pytest.raises(ValueError, match="masked out"):
        env.step({"agent_0": 0, "agent_1": 3})
    env.step({"agent_0": 1, "agent_1": 2})
    # the links read from the net file are SUMO's own
    api = task.sim.api
    for s in task.signals:
        sumo_links = api.trafficlight.getControlledLinks(s.id)
        assert [(a, b, k) for k, ((a, b, _),) in enumerate(sumo_links)] == list(s.links)
        assert set(s.lanes) == set(api.trafficlight.getControlledLanes(s.id))
        assert set(s.out_lanes) == {b for ((_, b, _),) in sumo_links}
    assert "BE_0" in task.tracked_lanes and "AB_0" in task.all_lanes, "out-only and incoming lanes both counted"
    env.close()


def test_route_file_context_is_only_the_sumo_seed(custom_net):
    net, routes = custom_net
    env = grid_v0.parallel_env(net_file=net, route_file=routes, max_cycles=12)
    assert [f.name for f in env.get_context_features()] == ["sumo_seed"]
    _, infos = env.reset(seed=3)
    ctx = env.context
    assert set(ctx) == {"sumo_seed", "agent_to_entity"} and env.context_phase is None
    assert "context_phase_index" not in infos["agent_0"]
    assert env.task.seed == ctx["sumo_seed"] and 0 <= ctx["sumo_seed"] <= 99_999

    def run(seed_value):
        env.reset(options={"context": {"sumo_seed": seed_value, "agent_to_entity": [0, 1]}})
        while env.agents:
            _, _, _, _, infos = env.step({a: 0 for a in env.agents})
        return episode_stats(infos["agent_0"])

    first = run(7)
    assert first["departed"] > 20 and run(7) == first
    env.close()
    test = grid_v0.parallel_env(net_file=net, route_file=routes, context_distribution="test")
    test.reset(seed=0)
    assert test.context["sumo_seed"] >= 100_000
    test.close()


def test_begin_time_starts_the_episode_where_the_demand_starts(custom_net, tmp_path):
    net, routes = custom_net
    late = tmp_path / "late.rou.xml"  # the same flows, from t = 1000 s on
    late.write_text(open(routes).read().replace('begin="0" end="3600"', 'begin="1000" end="3600"'))

    def run(**kwargs):
        env = grid_v0.parallel_env(net_file=net, route_file=str(late), max_cycles=20, **kwargs)
        env.reset(seed=0)
        clocks = [env.state()[-1]]
        while env.agents:
            _, _, _, _, infos = env.step({a: 0 for a in env.agents})
            clocks.append(env.state()[-1])
        env.close()
        return episode_stats(infos["agent_0"]), clocks, env.task.time

    at_zero, _, _ = run()
    assert at_zero["departed"] == 0  # 100 s from t = 0: the late demand never starts
    late_start, clocks, end = run(begin_time=1000)
    assert late_start["departed"] > 20 and end == 1100
    assert clocks[0] == 0.0 and clocks[-1] == pytest.approx(1.0)  # the state's clock counts from begin_time
    with pytest.raises(ValueError, match="begin_time"):
        cmarl_envs.make("traffic_grid3x4", begin_time=100)  # generated demand starts at 0
    with pytest.raises(ValueError, match="begin_time"):
        grid_v0.parallel_env(net_file=net, route_file=routes, begin_time=-5)


def test_route_file_on_the_generated_grid(custom_net, tmp_path):
    path = tmp_path / "grid.rou.xml"
    path.write_text(
        '<routes>\n    <flow id="f" from="left1A1" to="D1right1" begin="0" end="600" period="2"'
        ' departLane="best"/>\n</routes>\n'
    )
    env = cmarl_envs.make("traffic_grid3x4", route_file=str(path), max_cycles=40)
    assert env.metadata["name"] == "traffic_grid3x4_v0"
    env.reset(seed=0)
    while env.agents:
        _, _, _, _, infos = env.step({a: 0 for a in env.agents})
    assert episode_stats(infos["agent_0"])["departed"] > 20
    env.close()


def test_bad_arguments_are_refused(custom_net, tmp_path):
    net, routes = custom_net
    with pytest.raises(ValueError, match="net_file replaces the generated grid"):
        cmarl_envs.make("traffic_grid4x4", net_file=net, route_file=routes)
    with pytest.raises(ValueError, match="route_file"):
        grid_v0.parallel_env(net_file=net)
    with pytest.raises(FileNotFoundError, match="route_file"):
        grid_v0.parallel_env(net_file=net, route_file=str(tmp_path / "missing.rou.xml"))
    with pytest.raises(FileNotFoundError, match="net_file"):
        grid_v0.parallel_env(net_file=str(tmp_path / "missing.net.xml"), route_file=routes)
    with pytest.raises(ValueError, match="reward"):
        cmarl_envs.make("traffic_grid3x4", reward="speed")


# ---------------------------------------------------------------- rewards from raw SUMO counts
def _capacity(api, lane):
    return max(api.lane.getLength(lane) / VEHICLE_SPACE, 1.0)


def _queue_terms(api, tls_ids):
    """Per signal: mean over its incoming lanes of min(halting / capacity, 1); and over all lanes."""
    per, every = [], []
    for tls in tls_ids:
        lanes = list(dict.fromkeys(api.trafficlight.getControlledLanes(tls)))
        q = [min(api.lane.getLastStepHaltingNumber(x) / _capacity(api, x), 1.0) for x in lanes]
        per.append(np.mean(q))
        every += q
    return np.array(per), float(np.mean(every))


def _pressure_terms(api, tls_ids):
    """Per signal: -|sum over links of (in density - out density)| / links."""

    def rho(lane):
        return min(api.lane.getLastStepVehicleNumber(lane) / _capacity(api, lane), 1.0)

    out = []
    for tls in tls_ids:
        links = [link[0] for link in api.trafficlight.getControlledLinks(tls)]
        out.append(-abs(sum(rho(a) - rho(b) for a, b, _ in links)) / len(links))
    return np.array(out)


def _green_for(signal, lane):
    """The green of ``signal`` that serves incoming ``lane``."""
    k = next(k for a, _, k in signal.links if a == lane)
    return next(g for g, state in enumerate(signal.greens) if state[k] in "Gg")


def _scripted(reward, custom_net, steps=24, **kw):
    """The two-signal scenario under a fixed plan, every step: A serves W, B serves T.

    W -> E vehicles pass A and queue at B; N -> S vehicles queue at A; T -> W vehicles pass B
    and queue at A: no vehicle waits at two signals.
    """
    net, routes = custom_net
    env = grid_v0.parallel_env(
        net_file=net, route_file=routes, reward=reward, permute_agents=False, max_cycles=60, **kw
    )
    env.reset(options={"context": {"sumo_seed": 1}})
    a, b = env.task.signals
    plan = {"agent_0": _green_for(a, "WA_0"), "agent_1": _green_for(b, "TB_0")}
    for _ in range(steps):
        _, rew, _, _, infos = env.step(plan)
        yield env, rew["agent_0"], np.array([infos[a]["individual_reward"] for a in env.possible_agents])
    env.close()


def test_queue_reward_is_minus_the_mean_normalised_queue(custom_net):
    seen = 0.0
    for env, team, individual in _scripted("queue", custom_net):
        per, every = _queue_terms(env.task.sim.api, env.task.tls_ids)
        np.testing.assert_allclose(individual, -per)
        assert team == pytest.approx(-every)
        seen = min(seen, team)
    assert seen < -0.05, "queues formed"


def test_pressure_reward_is_minus_abs_link_pressure(custom_net):
    seen = []
    for env, team, individual in _scripted("pressure", custom_net):
        want = _pressure_terms(env.task.sim.api, env.task.tls_ids)
        np.testing.assert_allclose(individual, want)
        assert team == pytest.approx(want.mean())
        seen.append(team)
    assert min(seen) < -0.01


def test_wait_reward_is_the_drop_of_accumulated_waiting_time(custom_net):
    """W per signal from SUMO's per-vehicle accumulated waiting, where no vehicle waited before."""
    prev, rewards = np.zeros(2), []
    for env, team, individual in _scripted("wait", custom_net, steps=30):
        api, task = env.task.sim.api, env.task
        w = np.zeros(2)
        for i, tls in enumerate(task.tls_ids):
            for lane in dict.fromkeys(api.trafficlight.getControlledLanes(tls)):
                for v in api.lane.getLastStepVehicleIDs(lane):
                    w[i] += api.vehicle.getAccumulatedWaitingTime(v)
        # in this plan only B's queue waits, on lanes where its vehicles had not waited before,
        # so each vehicle's accumulated waiting is all on its current lane
        cap = np.array([sum(_capacity(api, x) for x in s.lanes) for s in task.signals])
        np.testing.assert_allclose(individual, (prev - w) / (task.delta_time * cap), atol=1e-9)
        assert team == pytest.approx((prev.sum() - w.sum()) / (task.delta_time * cap.sum()))
        prev = w
        rewards.append(team)
    assert min(rewards) < 0 and w.sum() > 100, "vehicles waited"


def test_pettingzoo_api_and_render_on_a_custom_net(custom_net):
    from pettingzoo.test import parallel_api_test

    net, routes = custom_net
    env = grid_v0.parallel_env(net_file=net, route_file=routes, max_cycles=60, action_mask_in_obs=True)
    parallel_api_test(env, num_cycles=150)
    env.close()
    env = grid_v0.parallel_env(net_file=net, route_file=routes, max_cycles=5, render_mode="rgb_array")
    env.reset(seed=0)
    env.step({a: 0 for a in env.agents})
    frame = env.render()
    assert frame.ndim == 3 and frame.dtype == np.uint8
    env.close()


@pytest.mark.parametrize("backend", ["auto", "traci"])
def test_wait_reward_is_the_same_after_a_reset(custom_net, backend):
    """Vehicle subscriptions end at a load: the next episode subscribes its vehicles afresh."""
    net, routes = custom_net
    env = grid_v0.parallel_env(net_file=net, route_file=routes, reward="wait", max_cycles=30, backend=backend)
    runs = []
    for _ in range(2):
        env.reset(seed=0)
        rewards = []
        while env.agents:
            _, rew, _, _, _ = env.step({a: 0 for a in env.agents})
            rewards.append(rew["agent_0"])
        runs.append(rewards)
    assert runs[0] == runs[1] and min(runs[0]) < 0
    env.close()
