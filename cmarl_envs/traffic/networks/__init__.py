"""SUMO networks: synthetic grids from ``netgenerate``, cached, and what a task reads from them.

:func:`grid_network` writes ``grid_<rows>x<cols>_<length>m_<lanes>l.net.xml`` under the
cache folder (``$CMARL_CACHE/traffic``, else ``~/.cache/cmarl/traffic``) on first use and
reuses it afterwards. Every junction is a traffic light (``-j traffic_light``:
``--tls.guess`` builds none on small grids) and every junction has four approaches
(``--grid.attach-length``: a fringe road with a dead end behind each border junction).

netgenerate names junctions ``<column letter><row digit>`` (``A0`` is the south-west
corner), fringe nodes ``bottom<c>``, ``top<c>``, ``left<r>``, ``right<r>``, and each edge
``<from><to>``.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from cmarl_envs.traffic._sumo import netgenerate_binary


@dataclass(frozen=True)
class Signal:
    """One signalised junction as the task sees it.

    :param id: the SUMO traffic-light id.
    :param xy: junction position, metres.
    :param lanes: incoming lanes, in the order of their first controlled link.
    :param lane_lengths: their lengths, metres.
    :param greens: the green link states of the net's program (states with no yellow,
        not all red), in program order; ``action k`` selects ``greens[k]``.
    """

    id: str
    xy: tuple[float, float]
    lanes: tuple[str, ...]
    lane_lengths: tuple[float, ...]
    greens: tuple[str, ...]

    def yellow(self, i: int, j: int) -> str:
        """The transition state from green ``i`` to green ``j``: links losing their green turn yellow."""
        a, b = self.greens[i], self.greens[j]
        return "".join("y" if sa in "Gg" and sb in "rs" else sa for sa, sb in zip(a, b))


@dataclass(frozen=True)
class Network:
    """A SUMO network file and its signals.

    :param net_file: path of the ``.net.xml``.
    :param signals: the signalised junctions, sorted by id.
    :param edges: every edge as ``(id, from_xy, to_xy)``, for drawing.
    """

    net_file: str
    signals: tuple[Signal, ...]
    edges: tuple[tuple[str, tuple[float, float], tuple[float, float]], ...]


def cache_dir() -> Path:
    """The folder generated networks are cached in."""
    root = os.environ.get("CMARL_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "cmarl"
    return base / "traffic"


def grid_network(rows: int, cols: int, length: float = 200.0, lanes: int = 2) -> Network:
    """The ``rows`` x ``cols`` grid with ``length``-metre blocks and ``lanes`` lanes per approach."""
    for name, value, least in (("rows", rows, 1), ("cols", cols, 1), ("lanes", lanes, 1)):
        if int(value) != value or value < least:
            raise ValueError(f"{name}={value!r}: expected an integer >= {least}")
    if rows * cols < 2:
        raise ValueError(f"a {rows}x{cols} grid has one signal: expected at least 2")
    if not 50.0 <= length <= 2000.0:
        raise ValueError(f"block length={length!r}: expected 50 to 2000 metres")
    path = cache_dir() / f"grid_{rows}x{cols}_{length:g}m_{lanes}l.net.xml"
    if not path.exists():
        _netgenerate(path, rows, cols, length, lanes)
    return read_network(str(path))


def _netgenerate(path: Path, rows: int, cols: int, length: float, lanes: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cmd = [
        netgenerate_binary(),
        "--grid",
        "--grid.x-number",
        str(cols),
        "--grid.y-number",
        str(rows),
        "--grid.length",
        f"{length:g}",
        "--grid.attach-length",
        f"{length:g}",
        "--default.lanenumber",
        str(lanes),
        "--default.junctions.type",
        "traffic_light",
        "--tls.yellow.time",
        "3",
        "--no-turnarounds",
        "true",
        "--no-warnings",
        "true",
    ]
    # Write to a temporary name, then rename: concurrent first uses never see half a file.
    fd, tmp = tempfile.mkstemp(suffix=".net.xml", dir=path.parent)
    os.close(fd)
    try:
        out = subprocess.run([*cmd, "-o", tmp], capture_output=True, text=True, timeout=120)
        if out.returncode != 0:
            raise RuntimeError(f"netgenerate failed ({out.returncode}): {out.stderr.strip()}")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def read_network(net_file: str) -> Network:
    """The signals (with incoming lanes and green phases) and edges of a SUMO network file."""
    root = ET.parse(net_file).getroot()
    junctions = {j.get("id"): (float(j.get("x")), float(j.get("y"))) for j in root.iter("junction")}
    lane_length, edges = {}, []
    for e in root.iter("edge"):
        if e.get("function") == "internal":
            continue
        edges.append((e.get("id"), junctions[e.get("from")], junctions[e.get("to")]))
        for lane in e.iter("lane"):
            lane_length[lane.get("id")] = float(lane.get("length"))
    links: dict[str, dict[int, str]] = {}
    for c in root.iter("connection"):
        tl = c.get("tl")
        if tl is not None:
            links.setdefault(tl, {})[int(c.get("linkIndex"))] = f"{c.get('from')}_{c.get('fromLane')}"
    signals = []
    for logic in root.iter("tlLogic"):
        tls = logic.get("id")
        if tls not in links:
            continue
        states = [p.get("state") for p in logic.iter("phase")]
        greens = tuple(s for s in states if "y" not in s.lower() and set(s) - set("rs"))
        lanes = tuple(dict.fromkeys(links[tls][k] for k in sorted(links[tls])))
        signals.append(
            Signal(tls, junctions[tls], lanes, tuple(lane_length[x] for x in lanes), tuple(dict.fromkeys(greens)))
        )
    if not signals:
        raise ValueError(f"{net_file}: no traffic light with controlled links")
    return Network(net_file, tuple(sorted(signals, key=lambda s: s.id)), tuple(edges))
