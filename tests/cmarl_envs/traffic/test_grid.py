"""Traffic grid mechanics on real SUMO: queues, min green, the morning/evening switch, processes."""

from __future__ import annotations

import gc

import numpy as np
import pytest

pytest.importorskip("libsumo")
pytest.importorskip("traci")

from sumo_procs import sumo_children

import cmarl_envs  # noqa: E402
from cmarl_envs.core.engine import episode_stats
from cmarl_envs.traffic import _sumo  # noqa: E402
from cmarl_envs.traffic.demand import grid_routes  # noqa: E402
from cmarl_envs.traffic.networks import grid_network  # noqa: E402

pytestmark = pytest.mark.sumo

BASE = {"arrival_rate": 140.0, "heavy_share": 0.8, "left_turn": 0.1, "right_turn": 0.1, "switch_time": 0.5}


def _free_libsumo() -> None:
    """Collect dropped envs; skip if a live env elsewhere in this process still holds libsumo."""
    gc.collect()
    if _sumo.libsumo_in_use():
        pytest.skip("another live env of this test process holds the libsumo slot")


def _lane_slots(env, tls: str, edge_prefix: str) -> list[int]:
    """Indices in a signal's density block of its lanes coming from ``edge_prefix``."""
    sig = next(s for s in env.task.signals if s.id == tls)
    return [j for j, lane in enumerate(sig.lanes) if lane.startswith(edge_prefix)]


def test_grid_network_is_cached_and_every_junction_is_a_light(tmp_path, monkeypatch):
    monkeypatch.setenv("CMARL_CACHE", str(tmp_path))
    net = grid_network(2, 3, length=150.0, lanes=1)
    path = tmp_path / "traffic" / "grid_2x3_150m_1l.net.xml"
    assert net.net_file == str(path) and path.exists()
    mtime = path.stat().st_mtime_ns
    assert grid_network(2, 3, length=150.0, lanes=1).net_file == net.net_file
    assert path.stat().st_mtime_ns == mtime, "the second use reads the cache"
    assert [s.id for s in net.signals] == ["A0", "A1", "B0", "B1", "C0", "C1"]
    assert all(len(s.lanes) == 4 and len(s.greens) == 2 for s in net.signals)
    edge_ids = {e for e, _, _ in net.edges}
    assert all(e in edge_ids for r in grid_routes(2, 3).edges for e in r)


def test_route_probabilities_follow_turn_ratios():
    routes = grid_routes(3, 4)
    for o in range(len(routes.origins)):
        p = routes.probabilities(o, 0.1, 0.2)
        assert p.sum() == pytest.approx(1.0)
        first = [p[k] for k, r in enumerate(routes.routes[o]) if routes.turns[r][0] == 0]
        assert sorted(first) == pytest.approx([0.1, 0.2])


def test_presets_spaces():
    for name, n in (("traffic_grid3x4", 12), ("traffic_grid4x4", 16)):
        env = cmarl_envs.make(name)
        assert env.n_agents == n and env.n_actions == 2 and env.obs_dim == 2 + 1 + 2 * 8
        assert env.state_dim == n * env.obs_dim + 1
    with pytest.raises(ValueError, match="num_envs"):
        cmarl_envs.core.registry.task_module("traffic_grid4x4").task_class(num_envs=2)
    with pytest.raises(ValueError, match="yellow_time"):
        cmarl_envs.make("traffic_grid3x4", yellow_time=6, delta_time=5)
    with pytest.raises(ValueError, match="backend"):
        cmarl_envs.make("traffic_grid3x4", backend="cityflow")


def _south_queue_at_a0(green: int) -> list[float]:
    """The queue of A0's southern approach, step by step, with every light held on ``green``."""
    env = cmarl_envs.make("traffic_grid3x4", permute_agents=False, max_cycles=30)
    _, infos = env.reset(seed=0, options={"context": BASE})
    i = [s.id for s in env.task.signals].index("A0")
    agent, G, L = f"agent_{i}", env.n_actions, env.task.n_lanes_max
    south = _lane_slots(env, "A0", "bottom0A0")
    queues = []
    for _ in range(20):
        obs, _, _, _, infos = env.step({a: green for a in env.agents})
        queues.append(float(obs[agent][G + 1 + L :][south].sum()))
    env.close()
    return queues


def test_queue_grows_on_a_lane_whose_light_stays_red():
    red = _south_queue_at_a0(1)  # green 1 is east-west: the southern approach is red
    assert red[-1] > red[8] > red[0] == 0.0, red
    green = _south_queue_at_a0(0)  # green 0 is north-south: the same approach flows
    assert max(green) < red[-1] / 2, (green, red)


def test_min_green_forbids_an_early_switch():
    env = cmarl_envs.make("traffic_grid3x4", permute_agents=False, max_cycles=10)
    obs, infos = env.reset(seed=0)
    G = env.n_actions
    assert all((infos[a]["action_mask"] == 1).all() for a in env.agents), "free to switch at the start"
    obs, _, _, _, infos = env.step({a: 1 for a in env.agents})  # switch: yellow 3 s, then 2 s of green 1
    for a in env.agents:
        assert infos[a]["action_mask"].tolist() == [0, 1]
        assert obs[a][G] == 0.0 and obs[a][:G].tolist() == [0.0, 1.0]
    with pytest.raises(ValueError, match="masked out"):
        env.step({a: 0 for a in env.agents})
    obs, _, _, _, infos = env.step({a: 1 for a in env.agents})  # green 1 has now lasted 7 s >= 5
    assert all(infos[a]["action_mask"].tolist() == [1, 1] and obs[a][G] == 1.0 for a in env.agents)
    env.close()


def test_morning_evening_switch_moves_flow_to_the_other_axis():
    env = cmarl_envs.make("traffic_grid3x4", permute_agents=False, max_cycles=120)
    env.reset(seed=0, options={"context": {**BASE, "heavy_share": 0.9, "switch_time": 0.5}})
    assert [p["name"] for p in env.context["schedule"]] == ["morning", "evening"]
    assert env.context["schedule"][1]["start"] == 60
    arr = env.task.arrivals
    morning, evening = arr.depart < 300.0, arr.depart >= 300.0
    assert arr.ns[morning].mean() > 0.8 and arr.ns[evening].mean() < 0.2
    # measured in the simulation: vehicles on north-south vs east-west approach lanes
    # an edge runs north-south when it comes from a bottom/top fringe or joins two nodes of one column (A0A1)
    ns_lane = np.array([lane.startswith(("bottom", "top")) or lane[0] == lane[2] for lane in env.task.all_lanes])
    phases, flows = [], {"morning": [], "evening": []}
    while env.agents:  # alternate the greens every 20 s, as a fixed-time plan
        _, _, _, _, infos = env.step({a: env.num_steps // 4 % 2 for a in env.agents})
        veh = env.task.sim.lane_counts()[0][: len(env.task.all_lanes)]  # incoming lanes come first
        phase = env.context_phase
        phases.append(phase)
        flows[phase].append((veh[ns_lane].sum(), veh[~ns_lane].sum()))
    assert phases[:59] == ["morning"] * 59 and phases[-1] == "evening"
    m = np.array(flows["morning"][20:])
    e = np.array(flows["evening"][30:])
    assert m[:, 0].mean() > 2 * m[:, 1].mean() and e[:, 1].mean() > 2 * e[:, 0].mean()
    env.close()


def _episode_metrics(backend: str, seed: int = 4, steps: int = 60):
    env = cmarl_envs.make("traffic_grid3x4", max_cycles=steps, backend=backend)
    _, infos = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    while env.agents:
        _, _, _, _, infos = env.step({a: int(rng.choice(np.flatnonzero(infos[a]["action_mask"]))) for a in env.agents})
    out = episode_stats(infos["agent_0"])
    assert out == env.metrics()
    env.close()
    return out


def test_same_seed_and_actions_give_identical_metrics_on_both_backends():
    first = _episode_metrics("auto")
    assert first["departed"] > 0 and first["finished_trips"] > 0 and first["mean_delay"] > 0
    assert first["mean_travel_time"] > 0 and first["mean_queue"] > 0
    assert _episode_metrics("auto") == first
    assert _episode_metrics("traci") == first, "libsumo and TraCI run the same SUMO"
    assert _episode_metrics("auto", seed=5) != first


def test_second_live_env_uses_traci_and_explicit_libsumo_is_refused():
    _free_libsumo()
    a = cmarl_envs.make("traffic_grid3x4", max_cycles=5, backend="libsumo")
    b = cmarl_envs.make("traffic_grid3x4", max_cycles=5)
    for env in (a, b):
        _, infos = env.reset(seed=1)
        env.step({x: 0 for x in env.agents})
    assert a.task.sim.backend == "libsumo" and b.task.sim.backend == "traci"
    c = cmarl_envs.make("traffic_grid3x4", max_cycles=5, backend="libsumo")
    c.reset(seed=1)
    with pytest.raises(RuntimeError, match="one simulation per process"):
        c.step({x: 0 for x in c.agents})
    # the first env was not clobbered: it goes on from t = 5 s
    a.step({x: 0 for x in a.agents})
    assert a.task.sim.time == 10.0
    a.close()
    assert not _sumo.libsumo_in_use()
    b.close()
    c.close()


def test_resets_and_close_leave_no_sumo_process_behind():
    before = set(sumo_children())  # other tests' envs may still be alive in this process
    env = cmarl_envs.make("traffic_grid3x4", max_cycles=3, backend="traci")
    for seed in range(20):
        env.reset(seed=seed)
        env.step({a: 0 for a in env.agents})
    assert len(set(sumo_children()) - before) == 1, "one private sumo, reloaded on each reset"
    env.close()
    assert set(sumo_children()) <= before
    env = cmarl_envs.make("traffic_grid3x4", max_cycles=3)
    for seed in range(20):
        env.reset(seed=seed)
        env.step({a: 0 for a in env.agents})
    env.close()
    assert set(sumo_children()) <= before


def test_dropped_env_frees_its_simulation():
    before = set(sumo_children())
    env = cmarl_envs.make("traffic_grid3x4", max_cycles=3, backend="traci")
    env.reset(seed=0)
    env.step({a: 0 for a in env.agents})
    assert len(set(sumo_children()) - before) == 1
    del env
    gc.collect()
    assert set(sumo_children()) <= before


def test_full_episode_observations_are_a_function_of_seed_and_actions():
    """The shared contract test's property, with actions in traffic's Discrete(2)."""
    actions = np.random.default_rng(1).integers(0, 2, size=(40, 12))

    def run(backend):
        env = cmarl_envs.make("traffic_grid3x4", max_cycles=40, backend=backend)
        obs, infos = env.reset(seed=11)
        trace, rewards = [np.stack(list(obs.values()))], []
        for a in actions:
            masks = {n: infos[n]["action_mask"] for n in env.agents}
            acts = {n: int(a[i]) if masks[n][a[i]] else int(np.argmax(masks[n])) for i, n in enumerate(env.agents)}
            obs, rew, _, _, infos = env.step(acts)
            trace.append(np.stack(list(obs.values())))
            rewards.append(rew["agent_0"])
        out = np.stack(trace), np.array(rewards), env.context, env.state()
        env.close()
        return out

    o1, r1, c1, s1 = run("auto")
    o2, r2, c2, s2 = run("traci")
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(s1, s2)
    assert c1 == c2 and o1[1:, :, 3:].any(), "vehicles were seen"


def test_dropped_libsumo_env_frees_the_slot():
    _free_libsumo()
    env = cmarl_envs.make("traffic_grid3x4", max_cycles=3)
    env.reset(seed=0)
    env.step({a: 0 for a in env.agents})
    assert env.task.sim.backend == "libsumo" and _sumo.libsumo_in_use()
    del env
    gc.collect()
    assert not _sumo.libsumo_in_use()


def _fixed_actions(masks: np.ndarray, t: int) -> np.ndarray:
    """Alternate the greens every 4 decisions where the mask allows it; ``[..., n]``."""
    want = np.full(masks.shape[:-1], t // 4 % 2)
    ok = np.take_along_axis(masks, want[..., None], axis=-1)[..., 0].astype(bool)
    return np.where(ok, want, masks.argmax(-1))


def test_async_vector_env_matches_envs_run_one_after_another():
    import gymnasium

    n, steps, kwargs = 4, 20, {"max_cycles": 20}
    vec = gymnasium.vector.AsyncVectorEnv([lambda: gymnasium.make("cmarl_envs/TrafficGrid3x4-v0", **kwargs)] * n)
    try:
        obs, _ = vec.reset(seed=list(range(n)))
        parallel_rewards = []
        for t in range(steps):
            obs, rew, _, trunc, info = vec.step(_fixed_actions(obs["action_mask"], t))
            parallel_rewards.append(rew)
        assert trunc.all()
        parallel_metrics = {k: info["cmarl_episode"][k] for k in ("mean_queue", "departed", "mean_travel_time")}
        assert (parallel_metrics["departed"] > 0).all() and (parallel_metrics["mean_travel_time"] > 0).all()
    finally:
        vec.close()
    for i in range(n):
        env = gymnasium.make("cmarl_envs/TrafficGrid3x4-v0", **kwargs)
        obs, _ = env.reset(seed=i)
        for t in range(steps):
            obs, rew, _, _, info = env.step(_fixed_actions(obs["action_mask"], t))
            assert rew == parallel_rewards[t][i]
        assert {k: info["cmarl_episode"][k] for k in parallel_metrics} == {k: v[i] for k, v in parallel_metrics.items()}
        env.close()


@pytest.mark.parametrize("turn_lane_length", [None, 60.0])
def test_turn_lanes_give_protected_lefts(tmp_path, monkeypatch, turn_lane_length):
    monkeypatch.setenv("CMARL_CACHE", str(tmp_path))
    from cmarl_envs.traffic.baselines import RandomController

    kw = {"rows": 2, "cols": 3, "turn_lanes": 1, "turn_lane_length": turn_lane_length}
    env = cmarl_envs.make("traffic_grid3x4", **kw, max_cycles=80, permute_agents=False)
    suffix = "200m" if turn_lane_length is None else "60m"
    assert (tmp_path / "traffic" / f"grid_2x3_200m_2l_1t{suffix}.net.xml").exists()
    task = env.task
    # 3 lanes per approach (the left one only turns left); 4 greens: through and protected left per axis
    assert env.n_actions == 4 and task.n_lanes_max == 12 and env.obs_dim == 4 + 1 + 24
    # netgenerate gives most signals a protected left per axis (4 greens), some only on one axis (3)
    four = 0
    for s in task.signals:
        assert len(s.greens) in (3, 4) and len(s.lanes) == 12
        lefts = {k for a, _, k in s.links if a.endswith("_2")}  # links from the left-turn lanes
        protected = [
            g
            for g in s.greens
            if "G" in {g[k] for k in lefts} and {g[k] for k in range(len(g)) if k not in lefts} == {"r"}
        ]
        assert len(protected) == len(s.greens) - 2, "the extra greens are protected lefts"
        four += len(s.greens) == 4
    assert four >= 2
    mask = task.action_mask()[0]
    assert (mask[:, 3] == (task.n_greens == 4)).all(), "a missing green is masked"
    if turn_lane_length is not None:
        assert all(".140.00_" in lane for lane in task.all_lanes), "the signal sees the short widened edge"
        assert all(len(e) == len(set(e)) for e in task.routes.edges)
    ctrl = RandomController(env, seed=0)
    obs, infos = env.reset(seed=0, options={"context": {**BASE, "left_turn": 0.3}})
    while env.agents:
        obs, _, _, _, infos = env.step(ctrl(obs, infos))
    stats = episode_stats(infos["agent_0"])
    assert stats["finished_trips"] > 50 and stats["teleports"] == 0
    env.close()
