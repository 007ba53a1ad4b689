"""A schematic frame of a signalised network (Pillow, no display, no sumo-gui).

Roads are drawn junction to junction, every lane a :data:`LANE_PX`-pixel strip on the
right of its direction (lane 0 outermost, as in SUMO), wider than life so that lanes and
queues stay visible at the scale of a whole network. Colours:

* a lane's fill is its queue, halting vehicles / capacity (grey empty, yellow at 0.2, red
  from 0.5): the observation's and the ``"queue"`` reward's quantity;
* each vehicle is a dot at its place along its lane (dark when halting, white when moving);
  vehicles crossing a junction are not drawn;
* at each incoming lane's stop line a bar shows the signal state of its links, as SUMO
  reports it (green when any link is green, red when all are red, yellow when yellow); a
  lane whose links went through yellow during the step just ended (frames are taken at
  decision times, when every signal shows a green) has a yellow tick behind its bar;
* each signal carries its agent-name index ``k`` (``agent_k``) in the corner beside it.

A caption gives the simulated time, the step, the demand phase in force and totals.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.core.render import Color, draw_text, wrap
from cmarl_envs.traffic.networks import Network

LANE_PX = 4.0
MAP_PX = 600  # the longer side of the network, in pixels
MARGIN = 14
BACKGROUND: Color = (236, 238, 232)
JUNCTION: Color = (90, 90, 90)
EMPTY_LANE: Color = (175, 175, 175)
HALF_QUEUE: Color = (250, 200, 40)
YELLOW_AT, RED_AT = 0.2, 0.5  # queue (halting / capacity) shown yellow, and red
FULL_QUEUE: Color = (215, 25, 25)
SIGNAL_COLOURS: dict[str, Color] = {"green": (0, 170, 60), "yellow": (255, 200, 0), "red": (220, 0, 0)}
HALTING: Color = (40, 20, 20)
MOVING: Color = (255, 255, 255)
LABEL: Color = (20, 40, 140)
CAPTION_BACKGROUND: Color = (250, 250, 246)


@dataclass(frozen=True)
class LaneGeometry:
    """Where one lane is drawn: pixel ``start`` to ``end`` (the stop line), ``across`` its unit normal."""

    start: NDArray[np.float64]
    end: NDArray[np.float64]
    across: NDArray[np.float64]
    length: float  # metres, SUMO's


@functools.lru_cache(maxsize=8)
def edge_lanes(net_file: str) -> dict[str, tuple[tuple[str, float], ...]]:
    """``{edge: ((lane id, length m), ...)}`` by lane index, for the non-internal edges of a net file."""
    out = {}
    for e in ET.parse(net_file).getroot().iter("edge"):
        if e.get("function") in ("internal", "crossing", "walkingarea") or e.get("from") is None:
            continue
        lanes = sorted(e.iter("lane"), key=lambda x: int(x.get("index")))
        out[e.get("id")] = tuple((x.get("id"), float(x.get("length"))) for x in lanes)
    return out


def queue_colour(q: float) -> Color:
    """Grey at 0, yellow at :data:`YELLOW_AT`, red from :data:`RED_AT` (queues rarely fill a whole block)."""
    q = float(np.clip(q, 0.0, RED_AT))
    if q < YELLOW_AT:
        lo, hi, f = EMPTY_LANE, HALF_QUEUE, q / YELLOW_AT
    else:
        lo, hi, f = HALF_QUEUE, FULL_QUEUE, (q - YELLOW_AT) / (RED_AT - YELLOW_AT)
    return tuple(int(round(a + (b - a) * f)) for a, b in zip(lo, hi))


def lane_signal(states: Sequence[str]) -> str:
    """``"green"``, ``"yellow"`` or ``"red"`` for a lane whose links show ``states``."""
    if any(c in "Gg" for c in states):
        return "green"
    if any(c in "yYuo" for c in states):
        return "yellow"
    return "red"


class TrafficDrawer:
    """The fixed geometry of a network's frame, built once; :meth:`draw` makes each frame.

    :param network: the task's network.
    """

    def __init__(self, network: Network) -> None:
        self.network = network
        pts = np.array([p for _, a, z in network.edges for p in (a, z)], float)
        self.lo, hi = pts.min(0), pts.max(0)
        span = max(float((hi - self.lo).max()), 1.0)
        self.scale = MAP_PX / span
        w, h = np.ceil((hi - self.lo) * self.scale).astype(int) + 2 * MARGIN
        self.map_size = (int(w), int(h))
        lanes_of = edge_lanes(network.net_file)
        self.lanes: dict[str, LaneGeometry] = {}
        self.road_px: dict[tuple[float, float], float] = {}  # junction -> half width of its widest road
        for e, a, z in network.edges:
            self._add_edge(lanes_of.get(e, ()), self.px(a), self.px(z), a, z)
        self._ends: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]] | None = None

    def px(self, p: Sequence[float]) -> NDArray[np.float64]:
        """Network point (metres) to pixel."""
        x = MARGIN + (p[0] - self.lo[0]) * self.scale
        return np.array([x, self.map_size[1] - MARGIN - (p[1] - self.lo[1]) * self.scale])

    def _add_edge(
        self, lanes: Sequence[tuple[str, float]], a: NDArray[np.float64], z: NDArray[np.float64], wa, wz
    ) -> None:
        d = z - a
        norm = float(np.hypot(*d))
        if norm < 1e-9 or not lanes:
            return
        d = d / norm
        right = np.array([-d[1], d[0]])  # the right of the direction of travel, in pixel space (y down)
        n = len(lanes)
        for k, (lane, length) in enumerate(lanes):
            off = (n - 1 - k + 0.5) * LANE_PX
            self.lanes[lane] = LaneGeometry(a + right * off, z + right * off, right, length)
        for j in (tuple(wa), tuple(wz)):
            self.road_px[j] = max(self.road_px.get(j, 0.0), n * LANE_PX)

    def _trimmed(self, g: LaneGeometry, ja: float, jz: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        d = g.end - g.start
        norm = max(float(np.hypot(*d)), 1e-9)
        u = d / norm
        return g.start + u * ja, g.end - u * jz

    def draw(
        self,
        queue: dict[str, float],
        states: Sequence[str],
        yellow: Sequence[str | None],
        vehicles: tuple[list[str], NDArray[np.float64], NDArray[np.float64]],
        labels: Sequence[str],
        caption: Sequence[str],
    ) -> NDArray[np.uint8]:
        """One frame.

        :param queue: ``{lane: halting / capacity}`` of the lanes the task tracks.
        :param states: every signal's link state string now.
        :param yellow: per signal, the yellow transition state it showed in the last step, or ``None``.
        :param vehicles: ``(lane ids, metres from the lane's start, speeds)`` of running vehicles.
        :param labels: ``labels[i]`` names signal ``i`` (its agent-name index).
        :param caption: lines under the map.
        """
        from PIL import Image, ImageDraw

        w, h = self.map_size
        cap_h = 8 + 17 * len(caption)
        image = Image.new("RGB", (w, h + cap_h), BACKGROUND)
        draw = ImageDraw.Draw(image)
        ends = self._lane_ends()
        for lane, (s, e) in ends.items():
            colour = queue_colour(queue[lane]) if lane in queue else EMPTY_LANE
            draw.line([tuple(s), tuple(e)], fill=colour, width=int(LANE_PX))
        signalised = {tuple(sig.xy) for sig in self.network.signals}
        for j, half in self.road_px.items():
            x, y = self.px(j)
            fill = JUNCTION if j in signalised else EMPTY_LANE  # dead ends and plain junctions in grey
            draw.rectangle([x - half, y - half, x + half, y + half], fill=fill)
        self._draw_vehicles(draw, ends, vehicles)
        self._draw_signals(draw, ends, states, yellow)
        for sig, text in zip(self.network.signals, labels):
            x, y = self.px(sig.xy)
            off = self.road_px.get(tuple(sig.xy), LANE_PX) + 3
            draw_text(draw, (x + off, y - off), text, fill=LABEL, size=15, anchor="ld")
        draw.rectangle([0, h, w, h + cap_h], fill=CAPTION_BACKGROUND)
        for k, line in enumerate(caption):
            draw_text(draw, (6, h + 4 + 17 * k), line, size=13, halo=None)
        return np.asarray(image, dtype=np.uint8).copy()

    def _lane_ends(self) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """Every lane's drawn ``(start, stop line)``: its strip without the junction squares."""
        if self._ends is None:
            self._ends = {lane: self._trimmed(g, self._junction_half(g.start), self._junction_half(g.end))
                          for lane, g in self.lanes.items()}  # fmt: skip
        return self._ends

    def _junction_half(self, p: NDArray[np.float64]) -> float:
        """Half the side of the junction square at the lane end ``p`` (0 where no junction)."""
        best, half = np.inf, 0.0
        for j, hw in self.road_px.items():
            dist = float(np.hypot(*(self.px(j) - p)))
            if dist < best:
                best, half = dist, hw
        return half + 1.0

    def _draw_vehicles(self, draw, ends, vehicles) -> None:
        lanes, where, speed = vehicles
        r = LANE_PX / 2
        for lane, m, v in zip(lanes, where, speed):
            g = self.lanes.get(lane)
            if g is None:  # inside a junction
                continue
            s, e = ends[lane]
            x, y = s + (e - s) * float(np.clip(m / max(g.length, 1e-9), 0.0, 1.0))
            draw.ellipse([x - r, y - r, x + r, y + r], fill=HALTING if v < 0.1 else MOVING, outline=(60, 60, 60))

    def _draw_signals(self, draw, ends, states, yellow) -> None:
        for i, sig in enumerate(self.network.signals):
            by_lane: dict[str, list[int]] = {}
            for lane, _, k in sig.links:
                by_lane.setdefault(lane, []).append(k)
            for lane, ks in by_lane.items():
                g = self.lanes.get(lane)
                if g is None:
                    continue
                _, e = ends[lane]
                u = (g.end - g.start) / max(float(np.hypot(*(g.end - g.start))), 1e-9)
                half = g.across * (LANE_PX / 2)
                colour = SIGNAL_COLOURS[lane_signal([states[i][k] for k in ks if k < len(states[i])])]
                draw.line([tuple(e - half), tuple(e + half)], fill=colour, width=3)
                was = yellow[i]
                if was is not None and any(k < len(was) and was[k] in "yY" for k in ks):
                    back = e - u * 4
                    draw.line([tuple(back - half), tuple(back + half)], fill=SIGNAL_COLOURS["yellow"], width=2)


def caption_lines(
    name: str, time: float, step: int, max_steps: int, phase: str | None, vehicles: int, halting: int, width: int
) -> list[str]:
    """The caption under a traffic frame."""
    head = f"{name}   t {time:.0f} s   step {step}/{max_steps}"
    if phase is not None:
        head += f"   demand: {phase}"
    head += f"   vehicles {vehicles}, halting {halting}"
    legend = [
        "lane: queue / capacity (grey 0, yellow 0.2, red 0.5+)",
        "dots: vehicles (dark: halting)",
        "bars: signal at the stop line (yellow tick: cleared this step)",
        "k = agent_k",
    ]
    return [head, *wrap(legend, width - 12, 13)]
