"""``rgb_array`` frames of a pymunk world: every shape, joint and goal, no display.

A frame is 400 x 400 pixels. Agents are blue, each with its agent-name index (``k`` for
``agent_k``) written beside the body rather than on it, so the per-episode shuffle of
names (``permute_agents``) can be read off a GIF; goals are green, labelled with the
index of the agent whose goal they are where goals are per agent; a task's goal that is
not a place (wheel's target speed) is written in the top-left corner.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import pymunk
from numpy.typing import NDArray

from cmarl_envs.core.render import Canvas, draw_text

if TYPE_CHECKING:
    from cmarl_envs.physics._pymunk import PhysicsBatch
    from cmarl_envs.physics._pymunk_reference import ReferencePhysicsBatch

AGENT = (66, 110, 230)
AGENT_TEXT = (20, 40, 140)
BODY = (120, 120, 120)
STATIC = (40, 40, 40)
GOAL = (80, 200, 100)
GOAL_TEXT = (20, 110, 40)
JOINT = (220, 60, 60)
#: radius of a shapeless agent (dispersion's), drawn as a point.
POINT_RADIUS = 0.035


def draw_world(
    world: PhysicsBatch | ReferencePhysicsBatch,
    b: int,
    n_agents: int,
    labels: Sequence[str],
    *,
    extent: float,
    goals: Sequence[tuple[NDArray[np.float64], float]] = (),
    goal_labels: Sequence[str] = (),
    hidden: Sequence[pymunk.Shape] = (),
    notes: Sequence[str] = (),
) -> NDArray[np.uint8]:
    """Draw env ``b``: goals under everything, then static geometry, bodies, agents, joints, labels.

    :param labels: ``labels[j]`` is written beside agent body ``j`` (its agent-name index).
    :param goals: ``(position, radius)`` markers.
    :param goal_labels: written beside ``goals[k]`` (empty: unlabelled).
    :param hidden: shapes not to draw (e.g. passage's gaps).
    :param notes: lines written in the top-left corner (a goal that is not a place).
    """
    if hasattr(world, "flush"):
        world.flush()  # the engine writes its last clamp to pymunk's bodies lazily
    canvas = Canvas(extent)
    for pos, r in goals:
        canvas.circle(pos, r, fill=GOAL)
    agent_bodies = world.bodies[b][:n_agents]
    agents = {id(body) for body in agent_bodies}
    for shape in world.env_shapes(b):
        if shape in hidden:
            continue
        is_agent = id(shape.body) in agents
        color = AGENT if is_agent else (STATIC if shape.body.body_type == pymunk.Body.STATIC else BODY)
        _draw_shape(canvas, shape, color)
    for body in agent_bodies:
        if not body.shapes:  # agents without collision shapes (dispersion) are drawn as points
            canvas.circle(body.position, POINT_RADIUS, fill=AGENT)
    for c in world.env_constraints(b):
        if isinstance(c, pymunk.PivotJoint):
            canvas.circle(c.a.local_to_world(c.anchor_a), 0.02, fill=JOINT)
    # labels last, so no body hides them
    for (pos, r), text in zip(goals, goal_labels):
        canvas.label(pos, r, text, color=GOAL_TEXT, size=12)
    for j, body in enumerate(agent_bodies):
        canvas.label(body.position, _body_radius(body), labels[j], color=AGENT_TEXT, size=14)
    for k, line in enumerate(notes):
        draw_text(canvas.draw, (6, 6 + 16 * k), line, size=13)
    return canvas.frame()


def _body_radius(body: pymunk.Body) -> float:
    """The radius of an agent's disc (its first circle), for placing its label."""
    for shape in body.shapes:
        if isinstance(shape, pymunk.Circle):
            return float(shape.radius)
    return POINT_RADIUS


def _draw_shape(canvas: Canvas, shape: pymunk.Shape, color: tuple[int, int, int]) -> None:
    body = shape.body
    if isinstance(shape, pymunk.Circle):
        canvas.circle(body.local_to_world(shape.offset), shape.radius, fill=color)
    elif isinstance(shape, pymunk.Segment):
        a, c = body.local_to_world(shape.a), body.local_to_world(shape.b)
        canvas.segment(a, c, max(2 * shape.radius, 0.01), fill=color)
    elif isinstance(shape, pymunk.Poly):
        canvas.polygon([body.local_to_world(v) for v in shape.get_vertices()], fill=color)
