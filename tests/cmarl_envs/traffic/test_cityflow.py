"""The CityFlow-to-SUMO converter and the city tasks, on small CityFlow files the tests write."""

from __future__ import annotations

import gzip
import json
import shutil
import xml.etree.ElementTree as ET

import numpy as np
import pytest

pytest.importorskip("libsumo")

from cityflow_files import VEHICLE, grid_roadnet, west_east_flows, write_dataset  # noqa: E402

import cmarl_envs  # noqa: E402
from cmarl_envs.traffic import datasets  # noqa: E402
from cmarl_envs.traffic.cityflow import CityFlowError, convert_cityflow  # noqa: E402
from cmarl_envs.traffic.networks import read_network  # noqa: E402

pytestmark = pytest.mark.sumo


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A converted 1 x 2 CityFlow grid and its files."""
    folder = tmp_path_factory.mktemp("cityflow")
    roadnet, flow = write_dataset(folder)
    return roadnet, flow, convert_cityflow(roadnet, flow, out_dir=folder / "sumo")


def test_network_counts_lanes_speeds_and_connections(small):
    roadnet, _, scenario = small
    source = json.loads(roadnet.read_text())
    assert scenario.network.signals == ("intersection_1_1", "intersection_2_1")
    assert len(scenario.network.fringe) == 6 and scenario.network.roads == len(source["roads"]) == 14
    root = ET.parse(scenario.net_file).getroot()
    edges = {e.get("id"): e for e in root.iter("edge") if e.get("function") is None}
    assert set(edges) == {r["id"] for r in source["roads"]}
    for e in edges.values():
        lanes = list(e.iter("lane"))
        assert len(lanes) == 3
        assert all(float(x.get("speed")) == pytest.approx(11.111, abs=0.01) for x in lanes)
        assert all(float(x.get("width")) == pytest.approx(4.0) for x in lanes)
    nodes = {j.get("id"): j.get("type") for j in root.iter("junction") if j.get("type") != "internal"}
    assert nodes["intersection_1_1"] == "traffic_light" and nodes["intersection_0_1"] == "dead_end"
    cons = [c for c in root.iter("connection") if c.get("via") is not None]
    assert len(cons) == scenario.network.lane_links == 2 * 4 * 3 * 3, "every lane link, nothing else"
    # CityFlow lane 0 (by the median) is SUMO's leftmost: a left turn leaves SUMO lane 2 of 3
    lefts = {(c.get("from"), c.get("fromLane")) for c in cons if c.get("dir") == "l"}
    rights = {(c.get("from"), c.get("fromLane")) for c in cons if c.get("dir") == "r"}
    assert {lane for _, lane in lefts} == {"2"} and {lane for _, lane in rights} == {"0"}


def test_signal_programs_are_the_light_phases(small):
    _, _, scenario = small
    net = read_network(scenario.net_file)
    for s in net.signals:
        assert len(s.greens) == 8, "the eight greens; the clearance is the yellow"
        assert len(s.links) == 36
    # the first green (west and east through) lets exactly those links and the right turns go
    api = _sim_links(scenario)
    s = net.signals[0]
    green = s.greens[0]
    for (a, b, k), (kind,) in zip(s.links, api[s.id]):
        go = green[k] in "Gg"
        assert go == (kind == "r" or (kind == "s" and _is_we(a))), (a, b, kind)
        if kind == "r":
            assert green[k] == "g", "right turns yield"
    root = ET.parse(scenario.net_file).getroot()
    logic = next(t for t in root.iter("tlLogic") if t.get("id") == s.id)
    durations = [float(p.get("duration")) for p in logic.iter("phase")]
    assert durations == [30.0, 5.0] * 8, "each green of its source duration, then the 5-s clearance as yellow"


def _is_we(lane: str) -> bool:
    """Whether the lane's road heads east (direction 0) or west (2)."""
    return lane.rsplit("_", 1)[0].rsplit("_", 1)[1] in ("0", "2")


def _sim_links(scenario) -> dict[str, list[tuple[str]]]:
    """SUMO's direction of each controlled link (``s``, ``l``, ``r``), per signal, by link index."""
    root = ET.parse(scenario.net_file).getroot()
    out: dict[str, dict[int, str]] = {}
    for c in root.iter("connection"):
        if c.get("tl") is not None:
            out.setdefault(c.get("tl"), {})[int(c.get("linkIndex"))] = c.get("dir")
    return {tl: [(d[k],) for k in sorted(d)] for tl, d in out.items()}


def test_flows_become_vehicles_on_connected_routes(small):
    _, flow, scenario = small
    d = scenario.demand
    # 0, 10, ..., 600: 61 vehicles, plus three single ones
    assert len(d.depart) == 61 + 3 and np.all(np.diff(d.depart) >= 0)
    assert d.routes[0] == ("road_0_1_0", "road_1_1_0", "road_2_1_0")
    assert len(d.type_ids) == 1
    route_file = ET.parse(scenario.route_file).getroot()
    vtype = route_file.find("vType")
    assert float(vtype.get("tau")) == 2.0 and float(vtype.get("accel")) == 2.0 and vtype.get("sigma") == "0"
    # reversed routes exist where the opposite roads do
    back = d.routes[d.reverse[0]]
    assert back == ("road_3_1_2", "road_2_1_2", "road_1_1_2")


def test_free_flow_travel_time_matches_length_over_speed(tmp_path):
    roadnet, flow = write_dataset(tmp_path, flows=[{"vehicle": VEHICLE, "route": west_east_flows()[0]["route"],
                                                    "interval": 1.0, "startTime": 0, "endTime": 0}])  # fmt: skip
    env = cmarl_envs.make("traffic_cityflow", roadnet_file=roadnet, flow_file=flow, max_cycles=40)
    env.reset(seed=0, options={"context": {"flow_seed": 0, "time_jitter": 0.0, "demand_scale": 1.0}})
    green = {a: 0 for a in env.agents}  # west-east through everywhere: never stopped
    for _ in range(40):
        *_, infos = env.step(green)
    stats = env.task.metrics.summary(env.task.sim)
    assert stats["finished_trips"] == 1
    length = sum(env.task.sim.api.lane.getLength(f"{e}_1") for e in west_east_flows()[0]["route"])
    free = length / 11.111
    # accelerating from the depart speed and the junction's internal lanes cost a few seconds
    assert free <= stats["mean_travel_time"] <= free + 15, (stats["mean_travel_time"], free)
    env.close()


def test_every_vehicle_is_inserted_and_context_draws_the_flow(small, tmp_path):
    roadnet, flow, _ = small
    env = cmarl_envs.make("traffic_cityflow", roadnet_file=roadnet, flow_file=flow, max_cycles=160)
    assert env.n_agents == 2 and env.n_actions == 8
    ctx = {"flow_seed": 3, "time_jitter": 5.0, "demand_scale": 1.0}
    env.reset(seed=0, options={"context": ctx})
    depart = env.task.flow[0].copy()
    base = env.task.demand.depart
    assert np.all(np.abs(np.sort(depart) - np.sort(base)) <= 5 + 1e-9) and not np.array_equal(depart, base)
    assert np.all(depart == np.round(depart)), "whole seconds, as PyTSC"
    fixed = {a: 0 for a in env.agents}
    for _ in range(160):
        env.step(fixed)
    stats = env.task.metrics.summary(env.task.sim)
    assert stats["departed"] == len(base), "every vehicle of the flow file was inserted"
    assert 0.0 <= stats["speed_delay"] <= 1.0 and stats["network_queue"] >= 0.0
    # the same context gives the same flow; another seed another
    env.reset(seed=1, options={"context": ctx})
    assert np.array_equal(env.task.flow[0], depart)
    env.reset(seed=1, options={"context": {**ctx, "flow_seed": 4}})
    assert not np.array_equal(env.task.flow[0], depart)
    env.reset(seed=1, options={"context": {**ctx, "demand_scale": 0.5}})
    assert 0.3 * len(base) < len(env.task.flow[0]) < 0.7 * len(base)
    env.close()


def test_cityflow_travel_time_runs_from_the_schedule_and_counts_the_vehicles_waiting_to_enter(tmp_path):
    """CityFlow's average travel time (``Engine::getAverageTravelTime``), against a per-vehicle count."""
    we = west_east_flows()[0]["route"]
    due = [{"vehicle": VEHICLE, "route": we, "interval": 1.0, "startTime": 0, "endTime": 0}] * 30  # all due at 0
    roadnet, flow = write_dataset(tmp_path, flows=due)
    env = cmarl_envs.make("traffic_cityflow", roadnet_file=roadnet, flow_file=flow, max_cycles=120,
                          delta_time=1, yellow_time=1, min_green=1)  # fmt: skip
    env.reset(seed=0, options={"context": {"flow_seed": 0, "time_jitter": 0.0, "demand_scale": 1.0}})
    task, arrival, waited = env.task, {}, 0
    scheduled = task.flow[0]
    for _ in range(120):
        *_, infos = env.step({a: 0 for a in env.agents})
        api = task.sim.api  # SUMO starts at the first step
        now, present = task.sim.time, set(api.vehicle.getIDList()) | set(api.simulation.getPendingVehicles())
        # SUMO stamps an arrival with the start of the 1-s step in which it happened
        arrival.update({j: now - 1 for j in range(task.next_vehicle) if f"v{j}" not in present and j not in arrival})
        stats = task.metrics.summary(task.sim)
        waited = max(waited, stats["vehicles_waiting_to_enter"])
        expected = np.mean([arrival.get(j, now) - scheduled[j] for j in range(task.next_vehicle)])
        # SUMO reports the finished trips' mean duration to 0.01 s
        assert stats["cityflow_travel_time"] == pytest.approx(expected, abs=0.01), now
    assert waited > 10 and 0 < len(arrival) < 30, "some waited to enter, some finished"
    # the family's own travel time counts from the insertion: it leaves out the wait and the waiting
    assert stats["travel_time_with_unfinished"] < stats["cityflow_travel_time"]
    env.close()


def test_train_and_test_contexts_are_disjoint(small):
    roadnet, flow, _ = small
    env = cmarl_envs.make("traffic_cityflow", roadnet_file=roadnet, flow_file=flow, max_cycles=2)
    train = [env.reset(seed=s)[1] and dict(env.context) for s in range(20)]
    env.close()
    env = cmarl_envs.make("traffic_cityflow", roadnet_file=roadnet, flow_file=flow, max_cycles=2,
                          context_distribution="test")  # fmt: skip
    test = [env.reset(seed=s)[1] and dict(env.context) for s in range(20)]
    env.close()
    assert all(c["flow_seed"] <= 99_999 and c["time_jitter"] <= 10 for c in train)
    assert all(c["flow_seed"] > 99_999 or c["time_jitter"] > 10 or not 0.9 <= c["demand_scale"] <= 1.1 for c in test)


def test_switch_reverses_the_evening_routes(small):
    roadnet, flow, _ = small
    env = cmarl_envs.make("traffic_cityflow", roadnet_file=roadnet, flow_file=flow, max_cycles=120, switch=True)
    ctx = {"flow_seed": 0, "time_jitter": 0.0, "demand_scale": 1.0, "switch_time": 0.5}
    env.reset(seed=0, options={"context": ctx})
    depart, route, _ = env.task.flow
    we, back = 0, env.task.demand.reverse[0]
    late = depart >= 300
    assert set(route[late & (route != 1)]) <= {back} and set(route[~late & (route != 1)]) <= {we}
    assert env.task.schedule(env.context)[1] == {"name": "evening", "start": 60}
    env.close()


def _real(net: dict) -> dict:
    return next(i for i in net["intersections"] if not i["virtual"])


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda n, f: n["roads"][0].pop("lanes"), "missing 'lanes'"),
        (lambda n, f: n["roads"][0]["lanes"][0].update(maxSpeed=-1), "must be positive"),
        (lambda n, f: _real(n)["roadLinks"][0].update(startRoad="nope"), "unknown road 'nope'"),
        (lambda n, f: _real(n)["trafficLight"]["lightphases"][1].update(availableRoadLinks=[99]), "not a road link"),
        (lambda n, f: f[0].update(route=["road_0_1_0", "road_2_1_0"]), "which no road link connects"),
        (lambda n, f: f[0].update(route=["ghost"]), "unknown road 'ghost'"),
        (lambda n, f: f[0].update(interval=0), "interval=0"),
        (lambda n, f: f[0]["vehicle"].update(length="long"), "vehicle length='long'"),
    ],
)
def test_bad_cityflow_files_name_the_element(tmp_path, edit, match):
    net, flows = grid_roadnet(1, 2), west_east_flows()
    flows[0] = {**flows[0], "vehicle": dict(flows[0]["vehicle"])}
    edit(net, flows)
    roadnet, flow = write_dataset(tmp_path, flows=flows)
    roadnet.write_text(json.dumps(net))
    with pytest.raises(CityFlowError, match=match):
        convert_cityflow(roadnet, flow, out_dir=tmp_path / "out")


def test_unreadable_files_and_wrong_arguments(tmp_path):
    roadnet, flow = write_dataset(tmp_path)
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(CityFlowError, match="not a readable JSON"):
        convert_cityflow(tmp_path / "broken.json", flow, out_dir=tmp_path / "o")
    with pytest.raises(FileNotFoundError, match="flow_file"):
        convert_cityflow(roadnet, tmp_path / "missing.json", out_dir=tmp_path / "o")
    with pytest.raises(TypeError, match="roadnet_file must be a path"):
        convert_cityflow(123, flow)
    with pytest.raises(ValueError, match="roadnet_file= and flow_file="):
        cmarl_envs.make("traffic_cityflow", roadnet_file=roadnet)
    with pytest.raises(TypeError, match="rows= is not an argument"):
        cmarl_envs.make("traffic_cityflow", roadnet_file=roadnet, flow_file=flow, rows=2)


def test_gzip_inputs_convert_the_same(small, tmp_path):
    roadnet, flow, scenario = small
    for path in (roadnet, flow):
        with gzip.open(tmp_path / f"{path.name}.gz", "wb") as f:
            f.write(path.read_bytes())
    again = convert_cityflow(tmp_path / "roadnet.json.gz", tmp_path / "flow.json.gz", out_dir=tmp_path / "gz")
    assert np.array_equal(again.demand.depart, scenario.demand.depart)
    assert read_network(again.net_file).signals == read_network(scenario.net_file).signals


def test_shipped_cities_checksums_and_sizes():
    for city, n in (("jinan_3x4", 12), ("hangzhou_4x4", 16), ("newyork_16x1", 16)):
        roadnet, flow = datasets.dataset_files(city)
        assert roadnet.suffix == ".gz" and datasets.CITIES[city].signals == n
        net = json.loads(gzip.open(roadnet).read())
        assert sum(not i["virtual"] for i in net["intersections"]) == n


def test_a_changed_dataset_file_is_refused(tmp_path, monkeypatch):
    data = datasets.CITIES["hangzhou_4x4"]
    folder = tmp_path / data.folder
    folder.mkdir()
    shutil.copy(datasets.HERE / data.folder / f"{data.roadnet}.gz", folder)
    (folder / data.flow).write_text("[]")
    monkeypatch.setenv("CMARL_CITYFLOW_DATA", str(tmp_path))
    with pytest.raises(datasets.DatasetError, match="not the original"):
        datasets.dataset_files("hangzhou_4x4")
    (folder / data.flow).unlink()
    assert datasets.dataset_files("hangzhou_4x4")[1].parent == datasets.HERE / data.folder


def test_city_tasks_are_registered():
    for name, n in (("traffic_jinan_3x4", 12), ("traffic_hangzhou_4x4", 16), ("traffic_newyork_16x1", 16)):
        env = cmarl_envs.make(name, max_cycles=2)
        assert env.n_agents == n and env.n_actions == 8 and env.metadata["name"] == f"{name}_v0"
        env.reset(seed=0)
        *_, infos = env.step({a: 0 for a in env.agents})
        env.close()
    assert "cmarl_envs/TrafficJinan3x4-v0" in __import__("gymnasium").registry


def test_a_switch_is_a_whole_step_of_yellow_then_min_green(small):
    """PyTSC's timing: yellow_time = delta_time = min_green = 5 s."""
    roadnet, flow, _ = small
    env = cmarl_envs.make("traffic_cityflow", roadnet_file=roadnet, flow_file=flow, max_cycles=10, permute_agents=False)
    task = env.task
    assert (task.delta_time, task.yellow_time, task.min_green) == (5, 5, 5)
    env.reset(seed=0, options={"context": {"flow_seed": 0, "time_jitter": 0.0, "demand_scale": 1.0}})
    *_, infos = env.step({"agent_0": 3, "agent_1": 0})
    assert task.sim.signal_states(["intersection_1_1"])[0] == task.signals[0].greens[3], "green 3 from t = 5 s"
    assert infos["agent_0"]["action_mask"].tolist() == [0, 0, 0, 1, 0, 0, 0, 0], "held: the new green's 5 s"
    assert infos["agent_1"]["action_mask"].sum() == 8
    *_, infos = env.step({"agent_0": 3, "agent_1": 0})
    assert infos["agent_0"]["action_mask"].sum() == 8
    env.close()


def test_continuing_episodes_are_slices_of_one_hour(small):
    """PyTSC's episodes: 360-s slices of one simulation; a new flow when the hour is over."""
    roadnet, flow, _ = small
    env = cmarl_envs.make("traffic_cityflow", roadnet_file=roadnet, flow_file=flow, max_cycles=12,
                          continuing=True, sim_length=180)  # fmt: skip
    task = env.task
    seen = []
    for episode in range(4):
        env.reset(seed=episode)
        seen.append((dict(env.context), task.time, task.window))
        while env.agents:
            *_, infos = env.step({a: 0 for a in env.agents})
        if episode == 1:
            assert env.task.metrics.summary(task.sim)["departed"] > 0
    strip = [{k: v for k, v in c.items() if k != "agent_to_entity"} for c, _, _ in seen]
    assert [t for _, t, _ in seen] == [0, 60, 120, 0] and [w for *_, w in seen] == [0, 1, 2, 0]
    assert strip[0] == strip[1] == strip[2] != strip[3], "one flow per hour, a new one after it"
    # an explicit context with another flow starts a new hour at once
    env.reset(seed=9)
    env.step({a: 0 for a in env.agents})
    env.reset(seed=9, options={"context": {**strip[3], "flow_seed": strip[3]["flow_seed"] + 1}})
    assert task.time == 0 and task.window == 0
    env.close()
    with pytest.raises(ValueError, match="whole number of episodes"):
        bad = cmarl_envs.make("traffic_cityflow", roadnet_file=roadnet, flow_file=flow, max_cycles=7,
                              continuing=True, sim_length=180)  # fmt: skip
        bad.reset(seed=0)
