"""Small CityFlow datasets written by the tests, in the layout of the Jinan/Hangzhou files.

A ``rows`` x ``cols`` grid of signalised intersections ``intersection_<c>_<r>`` (1-based,
virtual ones on the border), roads ``road_<c>_<r>_<d>`` leaving intersection (c, r) in
direction d (0 east, 1 north, 2 west, 3 south), three lanes each (0 left turn, 1 through,
2 right turn, from the median out), every lane linked to all three lanes of the next road,
and CityFlow's nine light phases: a 5-s clearance letting only right turns go, then the
eight standard greens of 30 s.
"""

from __future__ import annotations

import json
from pathlib import Path

_DIRS = [(1, 0), (0, 1), (-1, 0), (0, -1)]  # east, north, west, south
SPEED = 11.111
BLOCK = 300.0


def _road(c: int, r: int, d: int) -> str:
    return f"road_{c}_{r}_{d}"


def grid_roadnet(rows: int = 1, cols: int = 2) -> dict:
    """The road network JSON of a ``rows`` x ``cols`` CityFlow grid (see the module docstring)."""
    inner = {(c, r) for c in range(1, cols + 1) for r in range(1, rows + 1)}
    border = {(c + dc, r + dr) for c, r in inner for dc, dr in _DIRS} - inner
    roads, intersections = [], []
    for c, r in sorted(inner):
        for d, (dc, dr) in enumerate(_DIRS):  # out of (c, r), and back in from the neighbour
            for (ac, ar), dd in (((c, r), d), ((c + dc, r + dr), (d + 2) % 4)):
                bc, br = ac + _DIRS[dd][0], ar + _DIRS[dd][1]
                rid = _road(ac, ar, dd)
                if any(x["id"] == rid for x in roads):
                    continue
                roads.append({
                    "id": rid,
                    "points": [{"x": ac * BLOCK, "y": ar * BLOCK}, {"x": bc * BLOCK, "y": br * BLOCK}],
                    "lanes": [{"width": 4, "maxSpeed": SPEED}] * 3,
                    "startIntersection": f"intersection_{ac}_{ar}",
                    "endIntersection": f"intersection_{bc}_{br}",
                })  # fmt: skip
    for c, r in sorted(inner | border):
        iid = f"intersection_{c}_{r}"
        node = {"id": iid, "point": {"x": c * BLOCK, "y": r * BLOCK}, "width": 0 if (c, r) in border else 15}
        if (c, r) in border:
            node.update(virtual=True, roadLinks=[], trafficLight={"roadLinkIndices": [], "lightphases": []})
            intersections.append(node)
            continue
        links, index = [], {}
        for d, (dc, dr) in enumerate(_DIRS):  # arriving from the neighbour in direction d, heading d+2
            into = _road(c + dc, r + dr, (d + 2) % 4)
            heading = (d + 2) % 4
            for kind, out_dir, lane in (("turn_left", (heading + 1) % 4, 0), ("go_straight", heading, 1),
                                        ("turn_right", (heading + 3) % 4, 2)):  # fmt: skip
                index[(d, kind)] = len(links)
                links.append({
                    "type": kind, "startRoad": into, "endRoad": _road(c, r, out_dir), "direction": out_dir,
                    "laneLinks": [{"startLaneIndex": lane, "endLaneIndex": k, "points": []} for k in range(3)],
                })  # fmt: skip
        rights = [index[(d, "turn_right")] for d in range(4)]
        east, north, west, south = 0, 1, 2, 3  # the approach a vehicle arrives from
        pairs = [
            [(west, "go_straight"), (east, "go_straight")], [(north, "go_straight"), (south, "go_straight")],
            [(west, "turn_left"), (east, "turn_left")], [(north, "turn_left"), (south, "turn_left")],
            [(west, "go_straight"), (west, "turn_left")], [(east, "go_straight"), (east, "turn_left")],
            [(south, "go_straight"), (south, "turn_left")], [(north, "go_straight"), (north, "turn_left")],
        ]  # fmt: skip
        phases = [{"time": 5, "availableRoadLinks": rights}]
        phases += [{"time": 30, "availableRoadLinks": [index[p] for p in pair] + rights} for pair in pairs]
        node.update(virtual=False, roads=[], roadLinks=links,
                    trafficLight={"roadLinkIndices": list(range(len(links))), "lightphases": phases})  # fmt: skip
        intersections.append(node)
    return {"intersections": intersections, "roads": roads}


VEHICLE = {
    "length": 5.0, "width": 2.0, "maxPosAcc": 2.0, "maxNegAcc": 4.5, "usualPosAcc": 2.0, "usualNegAcc": 4.5,
    "minGap": 2.5, "maxSpeed": SPEED, "headwayTime": 2,
}  # fmt: skip


def west_east_flows(cols: int = 2, every: float = 10.0, until: float = 600.0) -> list:
    """One flow west to east along row 1 (a vehicle every ``every`` s), and single vehicles north-south at column 1."""
    we = [_road(0, 1, 0)] + [_road(c, 1, 0) for c in range(1, cols + 1)]
    ns = [_road(1, 2, 3), _road(1, 1, 3)]
    flows = [{"vehicle": VEHICLE, "route": we, "interval": every, "startTime": 0, "endTime": until}]
    flows += [{"vehicle": VEHICLE, "route": ns, "interval": 1.0, "startTime": t, "endTime": t} for t in (3, 50, 97)]
    return flows


def write_dataset(folder: Path, rows: int = 1, cols: int = 2, flows: list | None = None) -> tuple[Path, Path]:
    """``(roadnet.json, flow.json)`` of a small grid in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    roadnet, flow = folder / "roadnet.json", folder / "flow.json"
    roadnet.write_text(json.dumps(grid_roadnet(rows, cols)))
    flow.write_text(json.dumps(west_east_flows(cols) if flows is None else flows))
    return roadnet, flow
