"""SUMO networks: synthetic grids from ``netgenerate``, cached, and what a task reads from them.

:func:`grid_network` writes ``grid_<rows>x<cols>_<length>m_<lanes>l[_<k>t<len>m].net.xml``
under the cache folder (:func:`cmarl_envs.core.cache.cache_dir`: ``$CMARL_CACHE/traffic``, else
``$XDG_CACHE_HOME/cmarl/traffic``, else ``~/.cache/cmarl/traffic``; files readable by the group) on
first use and reuses it afterwards (the ``_<k>t<len>m`` part for ``turn_lanes=k``
dedicated left-turn lanes of ``len`` metres). Every junction is a traffic light (``-j traffic_light``:
``--tls.guess`` builds none on small grids) and every junction has four approaches
(``--grid.attach-length``: a fringe road with a dead end behind each border junction).

netgenerate names junctions ``<column letter><row digit>`` (``A0`` is the south-west
corner), fringe nodes ``bottom<c>``, ``top<c>``, ``left<r>``, ``right<r>``, and each edge
``<from><to>``.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from cmarl_envs.core.cache import cache_dir as core_cache_dir
from cmarl_envs.core.cache import share_mode, write_text_atomic
from cmarl_envs.core.checks import shown
from cmarl_envs.traffic._sumo import SumoError, netgenerate_binary


@dataclass(frozen=True)
class Signal:
    """One signalised junction as the task sees it.

    :param id: the SUMO traffic-light id.
    :param xy: junction position, metres.
    :param lanes: incoming lanes, in the order of their first controlled link.
    :param lane_lengths: their lengths, metres.
    :param greens: the green link states of the net's program (states with no yellow,
        not all red), in program order; ``action k`` selects ``greens[k]``.
    :param links: the controlled links ``(incoming lane, outgoing lane, link index)``, by
        link index; character ``k`` of a state is the signal of link index ``k``.
    :param out_lanes: the outgoing lanes of the links, in order of first appearance.
    :param out_lane_lengths: their lengths, metres.
    """

    id: str
    xy: tuple[float, float]
    lanes: tuple[str, ...]
    lane_lengths: tuple[float, ...]
    greens: tuple[str, ...]
    links: tuple[tuple[str, str, int], ...] = ()
    out_lanes: tuple[str, ...] = ()
    out_lane_lengths: tuple[float, ...] = ()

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
    """The folder generated networks are cached in: ``traffic/`` in :func:`cmarl_envs.core.cache.cache_dir`."""
    return core_cache_dir("traffic")


def grid_network(
    rows: int,
    cols: int,
    length: float = 200.0,
    lanes: int = 2,
    turn_lanes: int = 0,
    turn_lane_length: float | None = None,
) -> Network:
    """The ``rows`` x ``cols`` grid with ``length``-metre blocks and ``lanes`` lanes per approach.

    :param turn_lanes: dedicated left-turn lanes added on every approach (``netgenerate
        --turn-lanes``); the signals then get protected-left greens (4 greens instead of 2).
    :param turn_lane_length: their length, metres; ``None`` (default) for the whole block,
        which keeps one edge per block. A shorter length splits each approach into an
        upstream edge and a wider ``<edge>.<offset>`` edge of that length by the junction
        (the signal's incoming lanes are then those of the short edge).
    """
    for name, value, least in (
        ("rows", rows, 1),
        ("cols", cols, 1),
        ("lanes", lanes, 1),
        ("turn_lanes", turn_lanes, 0),
    ):
        if int(value) != value or value < least:
            raise ValueError(f"{name}={value!r}: expected an integer >= {least}")
    if rows * cols < 2:
        raise ValueError(f"a {rows}x{cols} grid has one signal: expected at least 2")
    if not 50.0 <= length <= 2000.0:
        raise ValueError(f"block length={length!r}: expected 50 to 2000 metres")
    turn = ""
    if turn_lanes:
        turn_lane_length = length if turn_lane_length is None else float(turn_lane_length)
        if not 5.0 <= turn_lane_length <= length:
            raise ValueError(f"turn_lane_length={turn_lane_length!r}: expected 5 to {length:g} metres (the block)")
        turn = f"_{turn_lanes}t{turn_lane_length:g}m"
    path = cache_dir() / f"grid_{rows}x{cols}_{length:g}m_{lanes}l{turn}.net.xml"
    if not path.exists():
        _netgenerate(path, rows, cols, length, lanes, turn_lanes, turn_lane_length)
    return read_network(str(path))


def _netgenerate(
    path: Path, rows: int, cols: int, length: float, lanes: int, turn_lanes: int = 0, turn_length: float | None = None
) -> None:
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
    if turn_lanes:
        # --tls.left-green.time gives the programs their protected-left phases
        cmd += ["--turn-lanes", str(turn_lanes), "--turn-lanes.length", f"{turn_length:g}"]
        cmd += ["--tls.left-green.time", "10"]
    # Write to a temporary name, then rename: concurrent first uses never see half a file.
    fd, tmp = tempfile.mkstemp(suffix=".net.xml", dir=path.parent)
    os.close(fd)
    try:
        out = subprocess.run([*cmd, "-o", tmp], capture_output=True, text=True, timeout=120)
        if out.returncode != 0:
            raise RuntimeError(f"netgenerate failed ({out.returncode}): {out.stderr.strip()}")
        share_mode(tmp)  # mkstemp's 0600 would hide a shared cache from the group
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _number(net_file: str, element: str, key: str, value: str | None, positive: bool = False) -> float:
    """Attribute ``key`` of ``element`` as a finite float (``> 0`` with ``positive``), else a :class:`SumoError`."""
    expected = "a finite number > 0" if positive else "a finite number"
    try:
        x = float(value)  # type: ignore[arg-type]  # None (a missing attribute) is a TypeError
    except (TypeError, ValueError):
        x = math.nan
    if not math.isfinite(x) or (positive and x <= 0):
        got = f"no {key!r} attribute" if value is None else f"{key}={value!r}"
        raise SumoError(f"net_file {net_file!r}: {element} must have {key} = {expected}, got {got}")
    return x


def _read_edges(root: ET.Element, net_file: str) -> tuple[dict, dict, list, dict]:
    """``(junction positions, lane lengths, edges to draw, edge -> its end junction)`` of a net file."""
    junctions = {}
    for j in root.iter("junction"):
        what = f"junction {j.get('id')!r}"
        junctions[j.get("id")] = (_number(net_file, what, "x", j.get("x")), _number(net_file, what, "y", j.get("y")))
    lane_length, edges, edge_to = {}, [], {}
    for e in root.iter("edge"):
        for lane in e.iter("lane"):
            lane_length[lane.get("id")] = _number(
                net_file, f"lane {lane.get('id')!r}", "length", lane.get("length"), positive=True
            )
        if e.get("function") in ("internal", "crossing", "walkingarea") or e.get("from") is None:
            continue
        for end in ("from", "to"):
            if e.get(end) not in junctions:
                raise SumoError(
                    f"net_file {net_file!r}: edge {e.get('id')!r} has {end}={e.get(end)!r}, "
                    "a junction the file does not define"
                )
        edges.append((e.get("id"), junctions[e.get("from")], junctions[e.get("to")]))
        edge_to[e.get("id")] = e.get("to")
    return junctions, lane_length, edges, edge_to


def _read_links(root: ET.Element, net_file: str, lane_length: dict) -> dict[str, dict[int, tuple[str, str]]]:
    """``{traffic light: {link index: (incoming lane, outgoing lane)}}`` of a net file's controlled connections."""
    links: dict[str, dict[int, tuple[str, str]]] = {}
    for c in root.iter("connection"):
        tl = c.get("tl")
        if tl is None:
            continue
        what = f"connection from={c.get('from')!r} to={c.get('to')!r} of traffic light {tl!r}"
        index = c.get("linkIndex")
        if index is None or not re.fullmatch(r"\s*[0-9]+\s*", index):
            got = "no 'linkIndex' attribute" if index is None else f"linkIndex={index!r}"
            raise SumoError(f"net_file {net_file!r}: {what} must have linkIndex = a whole number >= 0, got {got}")
        pair = (f"{c.get('from')}_{c.get('fromLane')}", f"{c.get('to')}_{c.get('toLane')}")
        for lane in pair:
            if lane not in lane_length:
                raise SumoError(f"net_file {net_file!r}: {what} uses lane {lane!r}, which the file does not define")
        links.setdefault(tl, {})[int(index)] = pair
    return links


def read_network(net_file: str) -> Network:
    """The signals (incoming lanes, links, outgoing lanes, green phases) and edges of a net file.

    A signal is a ``tlLogic`` (its first program) with controlled links; its greens are the
    program's states with no yellow that are not all red, de-duplicated, in program order.

    :raises TypeError: for a ``net_file`` that is no ``str`` path.
    :raises SumoError: for a file whose elements the task cannot use (a lane without a
        positive length, a junction without coordinates, an edge from a junction the file
        does not define, a controlled connection without a whole ``linkIndex`` or between
        lanes the file does not define, a phase without a state), naming the file and the element.
    """
    if not isinstance(net_file, str):
        raise TypeError(f"net_file must be a str path, got {shown(net_file)} ({type(net_file).__name__})")
    if not os.path.exists(net_file):
        raise FileNotFoundError(f"net_file {net_file!r} does not exist")
    if not os.path.isfile(net_file):
        raise FileNotFoundError(f"net_file {net_file!r} is not a file")
    try:
        root = ET.parse(net_file).getroot()
    except ET.ParseError as e:
        raise ValueError(f"net_file {net_file!r} is not valid XML: {e}") from None
    junctions, lane_length, edges, edge_to = _read_edges(root, net_file)
    links = _read_links(root, net_file, lane_length)
    signals, seen = [], set()
    for logic in root.iter("tlLogic"):
        tls = logic.get("id")
        if tls not in links or tls in seen:
            continue  # no controlled links, or a second program of the same signal
        seen.add(tls)
        states = [p.get("state") for p in logic.iter("phase")]
        if None in states:
            raise SumoError(f"net_file {net_file!r}: a phase of traffic light {tls!r} has no state attribute")
        greens = tuple(dict.fromkeys(s for s in states if "y" not in s.lower() and set(s) - set("rs")))
        if not greens:
            raise ValueError(f"{net_file}: traffic light {tls!r} has no green phase in its program")
        mine = links[tls]
        lanes = tuple(dict.fromkeys(mine[k][0] for k in sorted(mine)))
        outs = tuple(dict.fromkeys(mine[k][1] for k in sorted(mine)))
        if tls in junctions:
            xy = junctions[tls]
        else:  # a signal joining several junctions: the centre of the junctions it controls
            ends = {edge_to[e] for e in (lane.rsplit("_", 1)[0] for lane in lanes) if e in edge_to}
            pts = [junctions[j] for j in ends]
            if not pts:
                raise SumoError(
                    f"net_file {net_file!r}: traffic light {tls!r} is no junction and none of its lanes "
                    "ends at a junction the file defines"
                )
            xy = (sum(p[0] for p in pts) / len(pts), sum(p[1] for p in pts) / len(pts))
        signals.append(
            Signal(
                tls,
                xy,
                lanes,
                tuple(lane_length[x] for x in lanes),
                greens,
                tuple((a, b, k) for k, (a, b) in sorted(mine.items())),
                outs,
                tuple(lane_length[x] for x in outs),
            )
        )
    if not signals:
        raise ValueError(f"{net_file}: no traffic light with controlled links")
    return Network(net_file, tuple(sorted(signals, key=lambda s: s.id)), tuple(edges))


def demo_scenario() -> tuple[str, str]:
    """``(net_file, route_file)`` of ``traffic_net``'s default: the 4x4 grid with fixed flows.

    The route file (cached beside the grid as ``<grid>.flows.rou.xml``) holds one Poisson
    flow (``period="exp(...)"``) per boundary entry and exit on the opposite side, 100
    vehicles/h per entry in all, for 3,600 s, routed by SUMO at insertion.
    """
    net = grid_network(4, 4)
    path = Path(net.net_file).with_suffix("").with_suffix(".flows.rou.xml")
    if not path.exists():
        lines = ["<routes>"]
        entries = [(f"bottom{c}", f"top{c}") for c in range(4)] + [(f"left{r}", f"right{r}") for r in range(4)]
        entries += [(b, a) for a, b in entries]
        edges = {e for e, _, _ in net.edges}
        for origin, exit_node in entries:
            first = next(e for e in edges if e.startswith(origin) and not e.endswith(origin))
            last = next(e for e in edges if e.endswith(exit_node) and not e.startswith(exit_node))
            lines.append(
                f'    <flow id="{origin}_{exit_node}" from="{first}" to="{last}" begin="0" end="3600" '
                f'period="exp({100 / 3600:.6f})" departLane="best" departSpeed="max"/>'
            )
        lines.append("</routes>")
        write_text_atomic(path, "\n".join(lines) + "\n", suffix=".rou.xml")
    return net.net_file, str(path)
