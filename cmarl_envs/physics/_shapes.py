"""What both physics engines share: VMAS's constants, the world builder's type and shape helpers."""

from __future__ import annotations

from collections.abc import Callable

import pymunk

from cmarl_envs.core.checks import check_int, check_real

#: VMAS's defaults (``vmas/simulator/utils.py``, ``World.__init__``).
DT = 0.1  # seconds per control step
DRAG = 0.25  # fraction of velocity lost per control step
LINE_MIN_DIST = 4 / 600  # thickness VMAS gives lines and box edges
COLLISION_SLOP = 1e-3  # allowed overlap (pymunk's default 0.1 suits pixel worlds)
# Fraction of an overlap left after one second: 0 corrects it within the step. Bodies move
# by their pushed velocity before contacts are solved, and pymunk's default (0.9^60) lets
# a steady 0.7 N push sink 1.6 cm into a wall; with 0 it is about VMAS's spring overlap.
COLLISION_BIAS = 0.0

#: builds one env's world: ``build(space, static_body)`` adds the env's bodies, shapes and
#: joints to ``space``, its static geometry on ``static_body``, and returns its dynamic
#: bodies in a fixed order (added in that order, first).
Builder = Callable[[pymunk.Space, pymunk.Body], list[pymunk.Body]]


def check_engine_args(num_envs: int, dt: float, substeps: int) -> None:
    """Refuse a batch size, control period or substep count an engine cannot run."""
    if check_int("num_envs", num_envs) < 1:
        raise ValueError(f"num_envs={num_envs}: expected at least 1 env")
    if not check_real("dt", dt) > 0:
        raise ValueError(f"dt={dt}: expected a positive control period in seconds")
    if check_int("substeps", substeps) < 1:
        raise ValueError(f"substeps={substeps}: expected at least 1 pymunk step per control step")


def circle(
    space: pymunk.Space, mass: float, radius: float, *, collide: bool = True, rotatable: bool = False
) -> pymunk.Body:
    """A dynamic disc (VMAS ``Sphere``); non-rotatable bodies get infinite moment."""
    moment = pymunk.moment_for_circle(mass, 0, radius) if rotatable else float("inf")
    body = pymunk.Body(mass, moment)
    space.add(body)
    if collide:
        shape = pymunk.Circle(body, radius)
        shape.friction = shape.elasticity = 0.0
        space.add(shape)
    return body


def segment_shape(
    body: pymunk.Body, a: tuple[float, float], b: tuple[float, float], radius: float = LINE_MIN_DIST
) -> pymunk.Segment:
    """A frictionless segment of VMAS's line thickness on ``body``."""
    shape = pymunk.Segment(body, a, b, radius)
    shape.friction = shape.elasticity = 0.0
    return shape


def box_shape(body: pymunk.Body, center: tuple[float, float], size: tuple[float, float]) -> pymunk.Poly:
    """A frictionless solid box of ``size = (length_x, width_y)`` centred at ``center`` on ``body``."""
    hx, hy = size[0] / 2, size[1] / 2
    cx, cy = center
    shape = pymunk.Poly(body, [(cx - hx, cy - hy), (cx + hx, cy - hy), (cx + hx, cy + hy), (cx - hx, cy + hy)])
    shape.friction = shape.elasticity = 0.0
    return shape


def set_mass(body: pymunk.Body, mass: float, moment: float | None = None) -> None:
    """Change a body's mass (and moment) between episodes."""
    body.mass = float(mass)
    if moment is not None:
        body.moment = float(moment)
