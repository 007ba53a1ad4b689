"""Traffic frames on real SUMO: lane colour follows the queue, stop-line bars the signal state."""

from __future__ import annotations

import gc

import numpy as np
import pytest

pytest.importorskip("libsumo")
pytest.importorskip("PIL")

import cmarl_envs  # noqa: E402
from cmarl_envs.traffic import _sumo, draw  # noqa: E402

pytestmark = pytest.mark.sumo


@pytest.fixture
def env():
    gc.collect()
    backend = "traci" if _sumo.libsumo_in_use() else "auto"
    e = cmarl_envs.make("traffic_grid3x4", render_mode="rgb_array", permute_agents=False, backend=backend)
    e.reset(seed=0)
    yield e
    e.close()


def _pixel(frame: np.ndarray, xy) -> tuple[int, ...]:
    return tuple(int(c) for c in frame[int(round(xy[1])), int(round(xy[0]))])


def _stop_lines(env, i: int) -> dict[str, tuple[float, float]]:
    """Signal ``i``'s incoming lanes and where their stop-line bars are drawn."""
    ends = env.task._drawer._lane_ends()
    return {lane: tuple(ends[lane][1]) for lane in env.task.signals[i].lanes}


def test_frame_shape_dtype_and_caption(env):
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    w, h = env.task._drawer.map_size
    assert frame.shape[1] == w and frame.shape[0] > h, "a caption strip under the map"
    env.step({a: 0 for a in env.agents})
    assert env.render().shape == frame.shape


def test_lane_colour_follows_its_queue(env):
    task = env.task
    env.render()
    lane = task.signals[0].lanes[0]
    start, end = task._drawer._lane_ends()[lane]
    middle = tuple((np.asarray(start) + np.asarray(end)) / 2)
    assert _pixel(env.render(), middle) == draw.EMPTY_LANE
    k = task.tracked_lanes.index(lane)
    task.halting[k] = task.capacity[k]  # a full queue, as lane_counts would report it
    assert _pixel(env.render(), middle) == draw.FULL_QUEUE
    task.halting[k] = draw.YELLOW_AT * task.capacity[k]
    assert _pixel(env.render(), middle) == draw.HALF_QUEUE


def test_stop_line_colour_follows_the_phase_and_shows_the_yellow(env):
    task = env.task
    env.render()
    sig = task.signals[0]
    green0 = {a for a, _, k in sig.links if sig.greens[0][k] in "Gg"}
    lane = next(
        x for x in sig.lanes if x in green0 and all(sig.greens[1][k] in "rs" for a, _, k in sig.links if a == x)
    )
    bar = _stop_lines(env, 0)[lane]
    env.step({a: 0 for a in env.agents})
    assert _pixel(env.render(), bar) == draw.SIGNAL_COLOURS["green"]
    env.step({a: 1 for a in env.agents})  # every signal switches: this lane's links go yellow, then red
    frame = env.render()
    assert _pixel(frame, bar) == draw.SIGNAL_COLOURS["red"]
    g = task._drawer.lanes[lane]
    u = (g.end - g.start) / np.hypot(*(g.end - g.start))
    assert _pixel(frame, np.asarray(bar) - u * 4) == draw.SIGNAL_COLOURS["yellow"], "cleared through yellow"
    for _ in range(2):
        env.step({a: 1 for a in env.agents})
    assert _pixel(env.render(), np.asarray(bar) - u * 4) != draw.SIGNAL_COLOURS["yellow"], "only in the switch's step"


def test_vehicles_are_drawn_where_sumo_has_them(env):
    for _ in range(20):
        env.step({a: 0 for a in env.agents})
    lanes, where, speed = env.task.sim.vehicle_places()
    assert len(lanes) > 0
    frame = env.render()
    ends = env.task._drawer._lane_ends()
    drawn = 0
    for lane, m in zip(lanes, where):
        g = env.task._drawer.lanes.get(lane)
        if g is None:
            continue
        s, e = ends[lane]
        p = s + (e - s) * min(max(m / g.length, 0.0), 1.0)
        drawn += _pixel(frame, p) in (draw.MOVING, draw.HALTING)
    assert drawn >= len(lanes) // 2, "most vehicles show as dots (neighbours may overlap)"
