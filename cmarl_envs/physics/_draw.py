"""``rgb_array`` frames of a pymunk world: every shape, joint and goal, no display."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pymunk
from numpy.typing import NDArray

from cmarl_envs.core.render import Canvas
from cmarl_envs.physics._pymunk import PhysicsBatch

AGENT = (66, 110, 230)
BODY = (120, 120, 120)
STATIC = (40, 40, 40)
GOAL = (80, 200, 100)
JOINT = (220, 60, 60)


def draw_world(
    world: PhysicsBatch,
    b: int,
    n_agents: int,
    labels: Sequence[str],
    *,
    extent: float,
    goals: Sequence[tuple[NDArray[np.float64], float]] = (),
    hidden: Sequence[pymunk.Shape] = (),
) -> NDArray[np.uint8]:
    """Draw env ``b``: goals under everything, then static geometry, bodies, agents, joints.

    :param labels: ``labels[j]`` is written on agent body ``j`` (its agent-name index).
    :param goals: ``(position, radius)`` markers.
    :param hidden: shapes not to draw (e.g. passage's gaps).
    """
    canvas = Canvas(extent)
    for pos, r in goals:
        canvas.circle(pos, r, fill=GOAL)
    space = world.spaces[b]
    agents = {id(body): j for j, body in enumerate(world.bodies[b][:n_agents])}
    for shape in space.shapes:
        if shape in hidden:
            continue
        j = agents.get(id(shape.body))
        color = AGENT if j is not None else (STATIC if shape.body.body_type == pymunk.Body.STATIC else BODY)
        _draw_shape(canvas, shape, color, labels[j] if j is not None else "")
    for j, body in enumerate(world.bodies[b][:n_agents]):
        if not body.shapes:  # agents without collision shapes (dispersion) are drawn as points
            canvas.circle(body.position, 0.035, fill=AGENT, label=labels[j])
    for c in space.constraints:
        if isinstance(c, pymunk.PivotJoint):
            canvas.circle(c.a.local_to_world(c.anchor_a), 0.02, fill=JOINT)
    return canvas.frame()


def _draw_shape(canvas: Canvas, shape: pymunk.Shape, color: tuple[int, int, int], label: str) -> None:
    body = shape.body
    if isinstance(shape, pymunk.Circle):
        canvas.circle(body.local_to_world(shape.offset), shape.radius, fill=color, label=label)
    elif isinstance(shape, pymunk.Segment):
        a, c = body.local_to_world(shape.a), body.local_to_world(shape.b)
        canvas.segment(a, c, max(2 * shape.radius, 0.01), fill=color)
    elif isinstance(shape, pymunk.Poly):
        canvas.polygon([body.local_to_world(v) for v in shape.get_vertices()], fill=color)
