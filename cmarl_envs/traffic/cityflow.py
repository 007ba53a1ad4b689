"""CityFlow datasets in SUMO: a road network JSON and a flow JSON become a SUMO net and its demand.

CityFlow (Zhang et al., WWW 2019) is the simulator of the signal-control datasets the field
reports on (Jinan, Hangzhou, New York: CoLight, PressLight, MPLight, PyTSC, LibSignal). It
cannot be installed here; SUMO is our engine, so :func:`convert_cityflow` translates:

* **junctions**: every intersection becomes a node at its ``point``; a real one is a
  ``traffic_light`` node, a ``virtual`` one a ``dead_end`` fringe node where vehicles enter
  and leave;
* **edges**: every road becomes an edge along its ``points``, with its lanes' widths and
  speed limits. CityFlow numbers lanes from the median outwards, SUMO from the kerb in,
  so CityFlow lane ``i`` of an ``n``-lane road is SUMO lane ``n - 1 - i``;
* **connections**: every lane link of every road link (``startRoad``/``startLaneIndex`` to
  ``endRoad``/``endLaneIndex``) becomes a SUMO connection, and nothing else (no turnarounds);
* **signal programs**: the light phases become a static SUMO program. A phase that lets
  only right turns (or nothing) go is the source's clearance, its "yellow" (5 s in the
  three cities); every other phase is a green, of its own duration, and is followed by a
  yellow of the clearance's duration in which the links the clearance stops show ``y``.
  Right turns, and left turns that share a phase with an opposing through movement, get
  ``g`` (a green that yields) so that SUMO's right of way settles their conflicts; every
  other green link gets ``G``;
* **vehicles**: every flow entry becomes vehicles departing at ``startTime``,
  ``startTime + interval``, ... up to ``endTime`` (CityFlow's rule), on its road list as a
  route, with a ``vType`` of its vehicle parameters (length, width, min gap, max speed,
  usual acceleration and deceleration, emergency deceleration, headway as SUMO's ``tau``,
  no driver imperfection: CityFlow's car following is deterministic).

The plain XML goes through SUMO's own ``netconvert``, so the result is a valid SUMO net,
and then through the same load check as every other net (:func:`cmarl_envs.traffic._sumo.check_inputs`).
Results are cached by the SHA-256 of the two inputs under ``traffic/cityflow/`` of the cache
folder (:func:`cmarl_envs.core.cache.cache_dir`), written atomically.

The demand is returned as arrays (:class:`CityFlowDemand`) rather than as a vehicle file,
so that a task can draw each episode's flow from it (PyTSC's per-episode randomisation:
:meth:`CityFlowDemand.draw`); the route file holds the routes and vehicle types only.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import math
import os
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.core.cache import cache_dir, share_mode, write_text_atomic

#: bump when the conversion changes, so that cached nets are rebuilt.
CONVERTER_VERSION = 1
#: CityFlow vehicle parameters and their defaults (CityFlow's ``VehicleInfo``).
VEHICLE_DEFAULTS = {
    "length": 5.0,
    "width": 2.0,
    "maxPosAcc": 4.5,
    "maxNegAcc": 4.5,
    "usualPosAcc": 2.5,
    "usualNegAcc": 2.5,
    "minGap": 2.0,
    "maxSpeed": 16.66667,
    "headwayTime": 1.0,
}


class CityFlowError(ValueError):
    """A CityFlow file that cannot be converted: names the file and the element."""


def netconvert_binary() -> str:
    """Path of the ``netconvert`` executable of the ``eclipse-sumo`` wheel."""
    import sumo

    return os.path.join(sumo.SUMO_HOME, "bin", "netconvert")


def read_json(path: str | os.PathLike, what: str) -> Any:
    """A CityFlow JSON file (``.json`` or gzip-compressed ``.json.gz``), as data."""
    if not isinstance(path, (str, os.PathLike)) or isinstance(path, bytes):
        raise TypeError(f"{what} must be a path (str or os.PathLike), got {type(path).__name__} {path!r}")
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{what} {path!r} does not exist")
    opener = gzip.open if path.endswith(".gz") else open
    try:
        with opener(path, "rt", encoding="utf-8") as f:
            return json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError, OSError, EOFError) as e:
        raise CityFlowError(f"{what} {path!r} is not a readable JSON file: {e}") from None


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


# --------------------------------------------------------------------------- the network
def _field(obj: Mapping[str, Any], key: str, where: str, kind: type | tuple[type, ...]) -> Any:
    if not isinstance(obj, Mapping) or key not in obj:
        raise CityFlowError(f"{where}: missing {key!r}")
    value = obj[key]
    if kind in (int, float, (int, float)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise CityFlowError(f"{where}: {key}={value!r} is not a finite number")
    elif not isinstance(value, kind):
        raise CityFlowError(f"{where}: {key}={value!r} is not a {getattr(kind, '__name__', kind)}")
    return value


def _xy(point: Any, where: str) -> tuple[float, float]:
    return float(_field(point, "x", where, (int, float))), float(_field(point, "y", where, (int, float)))


@dataclass(frozen=True)
class _Road:
    id: str
    start: str
    end: str
    points: tuple[tuple[float, float], ...]
    widths: tuple[float, ...]
    speeds: tuple[float, ...]


def _parse_roads(net: Any, source: str) -> dict[str, _Road]:
    roads: dict[str, _Road] = {}
    for k, r in enumerate(_field(net, "roads", source, list)):
        where = f"{source}: roads[{k}]"
        rid = _field(r, "id", where, str)
        where = f"{source}: road {rid!r}"
        if rid in roads:
            raise CityFlowError(f"{where} appears twice")
        points = tuple(_xy(p, f"{where} point") for p in _field(r, "points", where, list))
        if len(points) < 2:
            raise CityFlowError(f"{where}: needs at least 2 points, got {len(points)}")
        lanes = _field(r, "lanes", where, list)
        if not lanes:
            raise CityFlowError(f"{where}: has no lanes")
        widths = tuple(float(_field(x, "width", f"{where} lane", (int, float))) for x in lanes)
        speeds = tuple(float(_field(x, "maxSpeed", f"{where} lane", (int, float))) for x in lanes)
        if min(widths) <= 0 or min(speeds) <= 0:
            raise CityFlowError(f"{where}: lane widths {widths} and speeds {speeds} must be positive")
        start = _field(r, "startIntersection", where, str)
        end = _field(r, "endIntersection", where, str)
        roads[rid] = _Road(rid, start, end, points, widths, speeds)
    if not roads:
        raise CityFlowError(f"{source}: has no roads")
    return roads


@dataclass(frozen=True)
class CityFlowNetwork:
    """What the conversion read from a CityFlow road network (for checks and the docs table)."""

    signals: tuple[str, ...]
    fringe: tuple[str, ...]
    roads: int
    lanes: int
    lane_links: int
    road_links: frozenset[tuple[str, str]]
    road_ends: dict[str, tuple[str, str]]


def _lane_links(
    links: list[Any],
    roads: dict[str, _Road],
    iid: str,
    where: str,
    road_links: set[tuple[str, str]],
    cons: list[str],
    order: list[tuple[str, str, int, int]],
) -> list[tuple[int, str]]:
    """One signal's lane links as SUMO connections (appended to ``cons`` and ``order``);
    returns ``(road link, movement type)`` per link, in state order."""
    index: list[tuple[int, str]] = []
    for j, link in enumerate(links):
        lw = f"{where} roadLinks[{j}]"
        a, b = _field(link, "startRoad", lw, str), _field(link, "endRoad", lw, str)
        for rid in (a, b):
            if rid not in roads:
                raise CityFlowError(f"{lw}: unknown road {rid!r}")
        if roads[a].end != iid or roads[b].start != iid:
            raise CityFlowError(f"{lw}: road {a!r} -> {b!r} does not pass through {iid!r}")
        kind = str(link.get("type", "go_straight"))
        road_links.add((a, b))
        for m, lane_link in enumerate(_field(link, "laneLinks", lw, list)):
            lk = f"{lw} laneLinks[{m}]"
            i0, i1 = _field(lane_link, "startLaneIndex", lk, int), _field(lane_link, "endLaneIndex", lk, int)
            n0, n1 = len(roads[a].widths), len(roads[b].widths)
            if not (0 <= i0 < n0 and 0 <= i1 < n1):
                raise CityFlowError(f"{lk}: lane {i0} of {a!r} ({n0} lanes) or {i1} of {b!r} ({n1}) does not exist")
            ends = f'from={quoteattr(a)} to={quoteattr(b)} fromLane="{n0 - 1 - i0}" toLane="{n1 - 1 - i1}"'
            cons.append(f"    <connection {ends}/>")
            order.append((a, b, n0 - 1 - i0, n1 - 1 - i1))
            index.append((j, kind))
    return index


def _plain_xml(
    net: Any, source: str
) -> tuple[dict[str, str], dict[str, list[tuple[str, str, int, int]]], CityFlowNetwork]:
    """The plain-XML files (nodes, edges, connections, signal programs) of a CityFlow road network,
    and each signal's lane links ``(from edge, to edge, from lane, to lane)`` in the order of its states."""
    roads = _parse_roads(net, source)
    nodes, cons, tls = ["<nodes>"], ["<connections>"], ["<tlLogics>"]
    signals, fringe, road_links, n_links = [], [], set(), 0
    seen: set[str] = set()
    order: dict[str, list[tuple[str, str, int, int]]] = {}  # per signal: its lane links, in state order
    for k, inter in enumerate(_field(net, "intersections", source, list)):
        iid = _field(inter, "id", f"{source}: intersections[{k}]", str)
        where = f"{source}: intersection {iid!r}"
        if iid in seen:
            raise CityFlowError(f"{where} appears twice")
        seen.add(iid)
        x, y = _xy(_field(inter, "point", where, dict), where)
        virtual = bool(inter.get("virtual", False))
        links = [] if virtual else _field(inter, "roadLinks", where, list)
        if virtual or not links:
            fringe.append(iid)
            nodes.append(f'    <node id={quoteattr(iid)} x="{x!r}" y="{y!r}" type="dead_end"/>')
            continue
        signals.append(iid)
        nodes.append(f'    <node id={quoteattr(iid)} x="{x!r}" y="{y!r}" type="traffic_light" tl={quoteattr(iid)}/>')
        index = _lane_links(links, roads, iid, where, road_links, cons, order.setdefault(iid, []))
        n_links += len(index)
        tls.extend(_program(inter, iid, where, links, index))
    nodes.append("</nodes>")
    cons.append("</connections>")
    tls.append("</tlLogics>")
    if not signals:
        raise CityFlowError(f"{source}: no intersection with road links (nothing to control)")
    for r in roads.values():
        for end in (r.start, r.end):
            if end not in seen:
                raise CityFlowError(f"{source}: road {r.id!r} ends at unknown intersection {end!r}")
    edges = ["<edges>"]
    for r in roads.values():
        shape = " ".join(f"{px!r},{py!r}" for px, py in r.points)
        n = len(r.widths)
        edges.append(
            f'    <edge id={quoteattr(r.id)} from={quoteattr(r.start)} to={quoteattr(r.end)} numLanes="{n}" '
            f'speed="{max(r.speeds)!r}" shape="{shape}">'
        )
        for i, (w, v) in enumerate(zip(r.widths, r.speeds)):
            edges.append(f'        <lane index="{n - 1 - i}" width="{w!r}" speed="{v!r}"/>')
        edges.append("    </edge>")
    edges.append("</edges>")
    info = CityFlowNetwork(
        tuple(signals), tuple(fringe), len(roads), sum(len(r.widths) for r in roads.values()), n_links,
        frozenset(road_links), {r.id: (r.start, r.end) for r in roads.values()},
    )  # fmt: skip
    files = {"nod": nodes, "edg": edges, "con": cons, "tll": tls}
    return {k: "\n".join(v) + "\n" for k, v in files.items()}, order, info


def _program(inter: Any, iid: str, where: str, links: list[Any], index: list[tuple[int, str]]) -> list[str]:
    """The static program of one intersection: each green, then its yellow (see the module docstring)."""
    light = _field(inter, "trafficLight", where, dict)
    phases = _field(light, "lightphases", f"{where} trafficLight", list)
    kinds = [str(link.get("type", "go_straight")) for link in links]
    starts = [link["startRoad"] for link in links]
    greens, clearance = [], []
    for p, phase in enumerate(phases):
        pw = f"{where} lightphases[{p}]"
        duration = float(_field(phase, "time", pw, (int, float)))
        available = _field(phase, "availableRoadLinks", pw, list)
        for j in available:
            if isinstance(j, bool) or not isinstance(j, int) or not 0 <= j < len(links):
                raise CityFlowError(f"{pw}: availableRoadLinks holds {j!r}, not a road link index < {len(links)}")
        on = set(available)
        if all(kinds[j] == "turn_right" for j in on):
            clearance.append((duration, on))
        else:
            greens.append((duration, on))
    if not greens:
        raise CityFlowError(f"{where}: no light phase lets anything but right turns go")
    yellow_time, always = (clearance[0][0], clearance[0][1]) if clearance else (0.0, set())
    out = [f'    <tlLogic id={quoteattr(iid)} type="static" programID="0" offset="0">']
    for duration, on in greens:
        through = {starts[j] for j in on if kinds[j] == "go_straight"}
        state = []
        for j, kind in index:
            if j not in on:
                state.append("r")
            elif kind == "turn_right" or (kind == "turn_left" and through - {starts[j]}):
                state.append("g")
            else:
                state.append("G")
        green = "".join(state)
        out.append(f'        <phase duration="{max(duration, 1.0)!r}" state="{green}"/>')
        if yellow_time > 0:
            stop = "".join("y" if c in "Gg" and j not in always else c for c, (j, _) in zip(green, index))
            out.append(f'        <phase duration="{yellow_time!r}" state="{stop}"/>')
    out.append("    </tlLogic>")
    return out


# --------------------------------------------------------------------------- the demand
@dataclass(frozen=True)
class CityFlowDemand:
    """Every vehicle of a flow file: departure (s, sorted), route index and vehicle type index.

    :param route_ids: the SUMO route id of each route index.
    :param routes: each route's road (edge) list; the flow file's routes first, then the
        reverse of each that can be driven backwards (for the morning/evening switch).
    :param type_ids: the SUMO vType id of each type index.
    :param reverse: ``reverse[k]`` the index of route ``k`` driven backwards (the opposite
        roads, in reverse order), or -1 where the network has no such route.
    """

    depart: NDArray[np.float64]
    route: NDArray[np.int64]
    vtype: NDArray[np.int64]
    route_ids: tuple[str, ...]
    routes: tuple[tuple[str, ...], ...]
    type_ids: tuple[str, ...]
    reverse: NDArray[np.int64]

    @property
    def horizon(self) -> float:
        """The last departure, seconds."""
        return float(self.depart[-1]) if len(self.depart) else 0.0

    def draw(
        self, rng: np.random.Generator, jitter: float = 0.0, scale: float = 1.0
    ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
        """One episode's vehicles ``(depart, route, vtype)``, sorted by departure.

        :param jitter: PyTSC's randomisation: each departure moves by a whole number of
            seconds drawn uniformly from ``[-j, j]``, ``j = round(jitter)`` (Python's rounding:
            7.6 gives 8, 10.5 gives 10), clipped to ``[0, horizon]``.
        :param scale: demand scale: each vehicle is kept with probability ``min(scale, 1)``;
            above 1, each gets a copy (with its own offset) with probability ``scale - 1``.
        """
        n, j = len(self.depart), int(round(jitter))
        keep = rng.random(n) < min(scale, 1.0)
        extra = rng.random(n) < max(scale - 1.0, 0.0)
        pick = np.concatenate([np.flatnonzero(keep), np.flatnonzero(extra)])
        offset = rng.integers(-j, j + 1, size=len(pick)) if j else np.zeros(len(pick), np.int64)
        depart = np.clip(self.depart[pick] + offset, 0.0, self.horizon)
        order = np.argsort(depart, kind="stable")
        return depart[order], self.route[pick][order], self.vtype[pick][order]


def _vehicle_params(vehicle: Any, where: str) -> tuple[tuple[str, float], ...]:
    if not isinstance(vehicle, Mapping):
        raise CityFlowError(f"{where}: vehicle must be an object, got {vehicle!r}")
    params = {}
    for key, default in VEHICLE_DEFAULTS.items():
        value = vehicle.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise CityFlowError(f"{where}: vehicle {key}={value!r} is not a finite number >= 0")
        params[key] = float(value)
    for key in ("length", "maxSpeed", "usualPosAcc", "usualNegAcc"):
        if params[key] <= 0:
            raise CityFlowError(f"{where}: vehicle {key}={params[key]!r} must be positive")
    return tuple(params.items())


def read_flows(
    flows: Any, source: str, road_links: frozenset[tuple[str, str]], ends: Mapping[str, tuple[str, str]]
) -> tuple[CityFlowDemand, list[tuple[tuple[str, float], ...]]]:
    """The vehicles of a CityFlow flow list, each route checked against the network, and the vehicle types.

    :param road_links: the ``(road, next road)`` pairs the network connects.
    :param ends: each road's ``(start, end)`` intersections.
    """
    roads = {pair: rid for rid, pair in ends.items()}
    if not isinstance(flows, list) or not flows:
        raise CityFlowError(f"{source}: expected a non-empty list of flows, got {type(flows).__name__}")
    route_index: dict[tuple[str, ...], int] = {}
    type_index: dict[tuple[tuple[str, float], ...], int] = {}
    departs, route_of, type_of = [], [], []
    for k, flow in enumerate(flows):
        where = f"{source}: flow {k}"
        route = tuple(_field(flow, "route", where, list))
        if not route or not all(isinstance(r, str) for r in route):
            raise CityFlowError(f"{where}: route must be a non-empty list of road ids, got {list(route)!r}")
        for r in route:
            if r not in ends:
                raise CityFlowError(f"{where}: route uses unknown road {r!r}")
        for a, b in zip(route, route[1:]):
            if (a, b) not in road_links:
                raise CityFlowError(f"{where}: route turns from {a!r} to {b!r}, which no road link connects")
        params = _vehicle_params(_field(flow, "vehicle", where, dict), where)
        start = float(_field(flow, "startTime", where, (int, float)))
        end = float(_field(flow, "endTime", where, (int, float)))
        interval = float(_field(flow, "interval", where, (int, float)))
        if start < 0 or interval <= 0:
            raise CityFlowError(f"{where}: startTime={start!r} must be >= 0 and interval={interval!r} > 0")
        if end < 0:  # CityFlow's -1: no end; bounded here by the hour the datasets span
            end = max(start, 3600.0)
        count = int(math.floor((end - start) / interval + 1e-9)) + 1 if end >= start else 0
        times = start + interval * np.arange(count)
        r = route_index.setdefault(route, len(route_index))
        t = type_index.setdefault(params, len(type_index))
        departs.append(np.asarray(times, float))
        route_of.append(np.full(len(times), r))
        type_of.append(np.full(len(times), t))
    depart = np.concatenate(departs)
    order = np.argsort(depart, kind="stable")
    routes = list(route_index)
    reverse = np.full(len(routes), -1, np.int64)
    for k, route in enumerate(list(routes)):
        back = tuple(roads.get((b, a)) for a, b in reversed([ends[r] for r in route]))
        if None in back or any((x, y) not in road_links for x, y in zip(back, back[1:])):
            continue
        if back not in route_index:
            route_index[back] = len(routes)
            routes.append(back)
        reverse[k] = route_index[back]
    demand = CityFlowDemand(
        depart[order],
        np.concatenate(route_of)[order].astype(np.int64),
        np.concatenate(type_of)[order].astype(np.int64),
        tuple(f"r{i}" for i in range(len(routes))),
        tuple(routes),
        tuple(f"cf{i}" for i in range(len(type_index))),
        np.concatenate([reverse, np.full(len(routes) - len(reverse), -1, np.int64)]),
    )
    return demand, list(type_index)


def _route_xml(demand: CityFlowDemand, types: Sequence[tuple[tuple[str, float], ...]]) -> str:
    lines = ["<routes>"]
    for tid, params in zip(demand.type_ids, types):
        p = dict(params)
        lines.append(
            f'    <vType id="{tid}" length="{p["length"]!r}" width="{p["width"]!r}" minGap="{p["minGap"]!r}" '
            f'maxSpeed="{p["maxSpeed"]!r}" accel="{p["usualPosAcc"]!r}" decel="{p["usualNegAcc"]!r}" '
            f'emergencyDecel="{max(p["maxNegAcc"], p["usualNegAcc"])!r}" tau="{max(p["headwayTime"], 0.01)!r}" '
            'sigma="0" speedDev="0"/>'
        )
    for rid, edges in zip(demand.route_ids, demand.routes):
        lines.append(f'    <route id="{rid}" edges="{" ".join(edges)}"/>')
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- the entry point
@dataclass(frozen=True)
class CityFlowScenario:
    """A converted CityFlow dataset: the SUMO files, the demand, and what was read.

    :param net_file: the SUMO ``.net.xml``.
    :param route_file: the routes and vehicle types (no vehicles: see :class:`CityFlowDemand`).
    :param demand: every vehicle of the flow file.
    :param network: counts read from the road network.
    :param sources: ``{"roadnet": sha256, "flow": sha256}`` of the inputs.
    """

    net_file: str
    route_file: str
    demand: CityFlowDemand
    network: CityFlowNetwork
    sources: dict[str, str]


def _run_netconvert(args: list[str], source: str) -> None:
    done = subprocess.run(
        [netconvert_binary(), *args, "--no-warnings", "true"],
        capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    if done.returncode != 0:
        raise CityFlowError(f"netconvert refused the conversion of {source}: {done.stderr.strip()[-2000:]}")


def _reorder_programs(tll: str, net_file: Path, order: dict[str, list[tuple[str, str, int, int]]]) -> str:
    """The programs with each state's characters moved to the link indices netconvert gave the links."""
    import xml.etree.ElementTree as ET

    index: dict[str, dict[tuple[str, str, int, int], int]] = {}
    for c in ET.parse(net_file).getroot().iter("connection"):
        if c.get("tl") is not None:
            key = (c.get("from"), c.get("to"), int(c.get("fromLane")), int(c.get("toLane")))
            index.setdefault(c.get("tl"), {})[key] = int(c.get("linkIndex"))
    out, current = [], ""
    for line in tll.splitlines():
        if "<tlLogic " in line:
            current = line.split('id="', 1)[1].split('"', 1)[0]
        elif 'state="' in line:
            head, state = line.split('state="', 1)
            state = state.split('"', 1)[0]
            links = order[current]
            where = [index.get(current, {}).get(link) for link in links]
            if None in where or sorted(where) != list(range(len(links))):
                raise CityFlowError(f"netconvert did not keep the lane links of signal {current!r} one to one")
            chars = [""] * len(links)
            for k, c in zip(where, state):
                chars[k] = c
            line = f'{head}state="{"".join(chars)}"/>'
        out.append(line)
    return "\n".join(out) + "\n"


def _netconvert(
    files: dict[str, str], order: dict[str, list[tuple[str, str, int, int]]], net_file: Path, source: str
) -> None:
    """Nodes, edges and connections first; then the programs, over the link indices netconvert chose."""
    with tempfile.TemporaryDirectory(dir=net_file.parent) as tmp:
        paths = {k: Path(tmp) / f"plain.{k}.xml" for k in files}
        for k, text in files.items():
            paths[k].write_text(text)
        first, out = Path(tmp) / "links.net.xml", Path(tmp) / "out.net.xml"
        _run_netconvert(
            [
                "--node-files", str(paths["nod"]), "--edge-files", str(paths["edg"]),
                "--connection-files", str(paths["con"]), "--no-turnarounds", "true",
                "--offset.disable-normalization", "true", "--tls.guess", "false",
                "--geometry.remove", "false", "-o", str(first),
            ],
            source,
        )  # fmt: skip
        programs = Path(tmp) / "programs.tll.xml"
        programs.write_text(_reorder_programs(files["tll"], first, order))
        _run_netconvert(["-s", str(first), "--tllogic-files", str(programs), "-o", str(out)], source)
        share_mode(str(out))
        os.replace(out, net_file)


def convert_cityflow(
    roadnet_file: str | os.PathLike, flow_file: str | os.PathLike, out_dir: str | os.PathLike | None = None
) -> CityFlowScenario:
    """Convert a CityFlow dataset (road network JSON, flow JSON; either may be ``.json.gz``) to SUMO.

    :param out_dir: where the SUMO files go; default ``traffic/cityflow/<digest>/`` of the cache.
    :return: the SUMO net and route files and the demand (see the module docstring).
    :raises CityFlowError: naming the file and the element that cannot be converted.
    """
    net = read_json(roadnet_file, "roadnet_file")
    flows = read_json(flow_file, "flow_file")
    sources = {"roadnet": file_sha256(roadnet_file), "flow": file_sha256(flow_file)}
    files, order, info = _plain_xml(net, os.fspath(roadnet_file))
    demand, types = read_flows(flows, os.fspath(flow_file), info.road_links, info.road_ends)
    if out_dir is None:
        key = hashlib.sha256(f"{CONVERTER_VERSION}:{sources['roadnet']}:{sources['flow']}".encode()).hexdigest()
        folder = cache_dir("traffic", "cityflow", key[:16])
    else:
        folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    net_file, route_file = folder / "city.net.xml", folder / "city.rou.xml"
    if not net_file.exists():
        _netconvert(files, order, net_file, os.fspath(roadnet_file))
    text = _route_xml(demand, types)
    if not route_file.exists() or route_file.read_text() != text:
        write_text_atomic(route_file, text, suffix=".rou.xml")
    return CityFlowScenario(str(net_file), str(route_file), demand, info, sources)
