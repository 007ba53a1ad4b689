"""Validation of the CityFlow-to-SUMO conversion on the three cities (issue 25; ``docs/traffic.md``).

For each city, from the shipped files:

1. **Counts**: intersections (signalised, virtual), roads, lanes, lane links and green phases
   of the CityFlow file against the junctions, edges, lanes, controlled connections and
   greens of the SUMO net.
2. **Routes**: every flow's route exists and is connected (the converter refuses a file
   otherwise), distinct routes, vehicles in the file.
3. **Free flow**: each distinct route driven by one vehicle alone, every signal green on
   every link, one departure every 30 s (vehicles rarely meet); its
   travel time against its length (edges and the junctions' internal lanes) over the
   speed limit (11.11 m/s in all three), as a ratio.
4. **Controllers**: full episodes (720 decisions of 5 s, the hour) of fixed-time (30-s
   greens, the source plan's) and max-pressure on the recorded flow (``time_jitter=0``,
   ``demand_scale=1``): vehicles inserted against the file's count, CityFlow's average
   travel time (``cityflow_travel_time``), finished trips' travel time, PyTSC's
   network queue and speed delay, SUMO's time loss.

   CityFlow's travel time (``cityflow_travel_time``) counts every vehicle due so far from its
   scheduled departure, those still waiting to enter included; ``travel_time_with_unfinished``
   counts from SUMO's insertion and leaves them out (both in the table).

    python benchmarks/cityflow_validation.py            # writes benchmarks/results/cityflow_validation.json
    python benchmarks/cityflow_validation.py --cities jinan_3x4 --skip-controllers
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import platform
import time
import xml.etree.ElementTree as ET
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import cmarl_envs
from cmarl_envs.traffic import _sumo
from cmarl_envs.traffic.baselines import FixedTimeController, MaxPressureController
from cmarl_envs.traffic.cityflow import convert_cityflow
from cmarl_envs.traffic.datasets import CITIES, dataset_files
from cmarl_envs.traffic.networks import read_network

OUT = Path(__file__).resolve().parent / "results" / "cityflow_validation.json"
RECORDED = {"flow_seed": 0, "time_jitter": 0.0, "demand_scale": 1.0}
#: CityFlow average travel time (s) that CoordLight's Table II reports (second hand, docs/traffic.md)
LITERATURE = {
    "jinan_3x4": {"fixed-time": 346.36, "max-pressure": 273.96, "dataset": "Jinan 1 (this file, 6,295 vehicles)"},
    "hangzhou_4x4": {"fixed-time": 359.44, "max-pressure": 348.98,
                     "dataset": "Hangzhou 2 (anon_4_4_hangzhou_real_5816, not this file)"},
    "newyork_16x1": {"dataset": "none reported for the 16 x 1 arterial"},
}  # fmt: skip


def counts(city: str) -> dict:
    roadnet, flow = dataset_files(city)
    source = json.loads(gzip.open(roadnet).read())
    flows = json.loads(gzip.open(flow).read())
    real = [i for i in source["intersections"] if not i.get("virtual")]
    scenario = convert_cityflow(roadnet, flow)
    root = ET.parse(scenario.net_file).getroot()
    junctions = [j for j in root.iter("junction") if j.get("type") != "internal"]
    edges = [e for e in root.iter("edge") if e.get("function") is None]
    net = read_network(scenario.net_file)
    return {
        "cityflow": {
            "signalised": len(real), "virtual": len(source["intersections"]) - len(real),
            "roads": len(source["roads"]), "lanes": sum(len(r["lanes"]) for r in source["roads"]),
            "lane_links": sum(len(rl["laneLinks"]) for i in real for rl in i["roadLinks"]),
            "greens": sorted({sum(1 for p in i["trafficLight"]["lightphases"] if p["time"] > 5) for i in real}),
            "flows": len(flows),
        },
        "sumo": {
            "traffic_lights": sum(j.get("type") == "traffic_light" for j in junctions),
            "dead_ends": sum(j.get("type") == "dead_end" for j in junctions),
            "edges": len(edges), "lanes": sum(len(list(e.iter("lane"))) for e in edges),
            "controlled_links": sum(len(s.links) for s in net.signals),
            "greens": sorted({len(s.greens) for s in net.signals}),
            # every route connected: convert_cityflow refuses a flow whose route is not
            "vehicles": len(scenario.demand.depart), "distinct_routes": int(len(set(scenario.demand.route))),
        },
    }  # fmt: skip


def free_flow(city: str, spacing: float = 30.0) -> dict:
    """Each distinct route alone, every link green: travel time over length / speed limit."""
    roadnet, flow = dataset_files(city)
    scenario = convert_cityflow(roadnet, flow)
    d = scenario.demand
    used = sorted(set(d.route.tolist()))
    net = read_network(scenario.net_file)
    sim = _sumo.open_simulation("auto", [])
    sim.load(["-n", scenario.net_file, "-r", scenario.route_file, "--time-to-teleport", "-1", *_sumo.BASE_OPTIONS])
    api = sim.api
    for s in net.signals:  # every link green: nothing but the road itself slows a vehicle
        api.trafficlight.setRedYellowGreenState(s.id, "G" * len(s.links))
    vtype = d.type_ids[0]
    for k, r in enumerate(used):
        api.vehicle.add(f"ff{k}", d.route_ids[r], typeID=vtype, depart=f"{k * spacing:.1f}", departSpeed="max")
    depart, ratio, length = {}, [], {}
    limit = min(api.vehicletype.getMaxSpeed(vtype), 11.111)
    t = 0.0
    while len(ratio) < len(used):
        t += 1.0
        api.simulationStep(t)
        for v in api.simulation.getDepartedIDList():
            depart[v] = t
        for v in api.vehicle.getIDList():  # distance so far, read while the vehicle is in the network
            length[v] = api.vehicle.getDistance(v)
        for v in api.simulation.getArrivedIDList():
            route = d.routes[used[int(v[2:])]]
            # the edges' lengths plus the junctions' internal lanes the vehicle drove (its odometer at the end)
            dist = max(length.get(v, 0.0), sum(api.lane.getLength(f"{e}_0") for e in route))
            ratio.append((t - depart[v]) / (dist / limit))
        if t > len(used) * spacing + 3600:
            stuck = [(v, api.vehicle.getRoadID(v), api.vehicle.getSpeed(v)) for v in api.vehicle.getIDList()]
            raise RuntimeError(
                f"{city}: free-flow vehicles did not all arrive: {len(ratio)} of {len(used)}, "
                f"running {stuck[:5]}, pending {len(api.simulation.getPendingVehicles())}"
            )
    sim.close()
    r = np.array(ratio)
    return {"routes": len(used), "ratio_median": float(np.median(r)), "ratio_p95": float(np.percentile(r, 95)),
            "ratio_max": float(r.max()), "ratio_min": float(r.min())}  # fmt: skip


class FirstGreens:
    """A controller restricted to each signal's first ``k`` greens (the four paired phases of the
    cities' files: through west-east, through north-south, left west-east, left north-south)."""

    def __init__(self, ctrl: FixedTimeController | MaxPressureController, k: int) -> None:
        self.ctrl, self.k = ctrl, k
        self.ctrl.task.n_greens = np.minimum(self.ctrl.task.n_greens, k)  # the fixed-time cycle's length

    def __call__(self, obs: dict, infos: dict) -> dict:
        masks = self.ctrl._masks(infos).copy()
        masks[:, self.k :] = 0
        actions = self.ctrl.entity_actions(masks)
        perm, names = self.ctrl.task.agent_to_entity[0], self.ctrl.env.possible_agents
        return {names[i]: int(actions[perm[i]]) for i in range(len(names)) if names[i] in set(self.ctrl.env.agents)}


def controller_episode(city: str, which: str) -> dict:
    env = cmarl_envs.make(f"traffic_{city}")
    kind, _, phases = which.partition(" ")
    ctrl = FixedTimeController(env, green_time=30) if kind == "fixed-time" else MaxPressureController(env)
    if phases == "(4 phases)":
        ctrl = FirstGreens(ctrl, 4)
    obs, infos = env.reset(seed=0, options={"context": RECORDED})
    start = time.perf_counter()
    while env.agents:
        obs, _, _, _, infos = env.step(ctrl(obs, infos))
    out = env.metrics()
    out["wall_s"] = time.perf_counter() - start
    env.close()
    return out


CONTROLLERS = ("fixed-time", "max-pressure", "fixed-time (4 phases)", "max-pressure (4 phases)")
NAMES = {"jinan_3x4": "Jinan", "hangzhou_4x4": "Hangzhou", "newyork_16x1": "New York"}


def markdown(results: dict) -> str:
    """The tables of ``docs/traffic.md`` from the results file."""
    cities = [c for c in CITIES if c in results]
    head = "| | " + " | ".join(NAMES[c] for c in cities) + " |\n|---|" + "---|" * len(cities) + "\n"
    rows = [
        ("signalised intersections / SUMO traffic lights", "signalised", "traffic_lights"),
        ("virtual intersections / SUMO dead ends", "virtual", "dead_ends"),
        ("roads / edges", "roads", "edges"), ("lanes / lanes", "lanes", "lanes"),
        ("lane links / controlled connections", "lane_links", "controlled_links"),
        ("green phases per signal / greens read from the net", "greens", "greens"),
        ("flow entries / vehicles", "flows", "vehicles"),
    ]  # fmt: skip
    out = ["**Counts** (CityFlow file / SUMO net):\n", head.rstrip("\n")]
    for label, a, b in rows:
        cells = []
        for c in cities:
            x, y = results[c]["counts"]["cityflow"][a], results[c]["counts"]["sumo"][b]
            cells.append(f"{x} / {y}".replace("[", "").replace("]", ""))
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    routes = [results[c]["counts"]["sumo"] for c in cities]
    out.append("| distinct routes, all connected | " + " | ".join(str(r["distinct_routes"]) for r in routes) + " |")
    ff = [results[c]["free_flow"] for c in cities]
    out.append(
        "| free-flow travel time / (length / speed limit): median, 95th pct, max | "
        + " | ".join(f"{f['ratio_median']:.3f}, {f['ratio_p95']:.3f}, {f['ratio_max']:.3f}" for f in ff)
        + " |"
    )
    out += ["", "**Controllers**, one episode of the hour on the recorded flow (ATT: CityFlow's average travel time, "
            "every vehicle due from its scheduled departure, unfinished trips and those waiting to enter counted to "
            "the end; from insertion: the same over the inserted vehicles only, from SUMO's insertion; literature: "
            "CityFlow, CoordLight's Table II):", "",
            "| city | controller | inserted / in file | waiting to enter | ATT (s) | ATT from insertion (s) | "
            "finished trips' travel time (s) | network queue | speed delay | time loss (s) | literature ATT (s) |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for c in cities:
        n = results[c]["counts"]["sumo"]["vehicles"]
        lit = results[c]["literature_att"]
        for which in CONTROLLERS:
            if which not in results[c]:
                continue
            m = results[c][which]
            ref = lit.get(which.split(" ")[0]) if which.endswith("(4 phases)") else None
            out.append(
                f"| {NAMES[c]} | {which} | {m['departed']:,} / {n:,} | {m['vehicles_waiting_to_enter']:,} | "
                f"{m['cityflow_travel_time']:.1f} | {m['travel_time_with_unfinished']:.1f} | "
                f"{m['mean_travel_time']:.1f} | {m['network_queue']:.1f} | {m['speed_delay']:.3f} | "
                f"{m['mean_delay']:.1f} | {'' if ref is None else f'{ref:.1f}'} |"
            )
    return "\n".join(out) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cities", nargs="+", default=list(CITIES), choices=list(CITIES))
    parser.add_argument("--skip-controllers", action="store_true")
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=list(CONTROLLERS))
    parser.add_argument("--markdown", action="store_true", help="print the docs tables from the results file")
    args = parser.parse_args()
    results = json.loads(OUT.read_text()) if OUT.exists() else {}
    if args.markdown:
        print(markdown(results), end="")
        return
    for city in args.cities:
        row = results.get(city, {})
        row.update(counts=counts(city), free_flow=free_flow(city), literature_att=LITERATURE[city])
        print(city, json.dumps(row["counts"]), json.dumps(row["free_flow"]), flush=True)
        if not args.skip_controllers:
            for which in args.controllers:
                row[which] = controller_episode(city, which)
                m = row[which]
                print(f"  {which}: departed {m['departed']} of {row['counts']['sumo']['vehicles']}, "
                      f"ATT {m['cityflow_travel_time']:.1f} s (from insertion {m['travel_time_with_unfinished']:.1f}), "
                      f"waiting {m['vehicles_waiting_to_enter']}, finished {m['mean_travel_time']:.1f} s, "
                      f"queue {m['network_queue']:.1f}, delay {m['speed_delay']:.3f}, "
                      f"{m['wall_s']:.0f} s wall", flush=True)  # fmt: skip
        results[city] = row
        _write(results)  # after each city: an interrupted run keeps what it measured


def _write(results: dict) -> None:
    results["_machine"] = {
        "when": datetime.now(timezone.utc).isoformat(timespec="seconds"), "platform": platform.platform(),
        "cpus": os.cpu_count(), "load": os.getloadavg(),
    }  # fmt: skip
    OUT.parent.mkdir(parents=True, exist_ok=True)
    tmp = OUT.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(results, indent=1) + "\n")
    os.replace(tmp, OUT)


if __name__ == "__main__":
    main()
