"""B pymunk spaces stepped with VMAS's integration rule, read and written as arrays.

VMAS (``vmas/simulator/core.py``) applies drag once per control step, at the first
substep (``v <- v * (1 - drag)``), then integrates ``v <- v + (F/m + g) * sub_dt`` and
then ``x <- x + v * sub_dt`` per substep (semi-implicit Euler), and clamps positions to
the world's semidims.

pymunk's own step integrates positions *before* velocities (``x += v dt`` with the
previous velocity, then ``v += F/m dt``), which would lag VMAS by one step of
acceleration. :class:`PhysicsBatch` therefore does the velocity update itself: per
substep it writes ``v + (F/m + g) sub_dt`` (after drag at the first) with pymunk's batch
API (one call per space, not per body), then lets pymunk move the bodies and resolve
contacts with no force or gravity of its own, and reads the state back in one call per
space. Without contacts this is VMAS's integration exactly; terminal speed under a
constant force is VMAS's ``(F/m) * dt / drag``.

What differs: pymunk resolves contacts with rigid impulses where VMAS uses soft springs
(``collision_force * softplus(penetration)``), so bodies overlap at most by
``collision_slop`` instead of a force-dependent few millimetres, and a contact changes a
body's velocity at the end of a substep rather than through the substep's force.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pymunk
import pymunk.batch as pb
from numpy.typing import NDArray

#: VMAS's defaults (``vmas/simulator/utils.py``, ``World.__init__``).
DT = 0.1  # seconds per control step
DRAG = 0.25  # fraction of velocity lost per control step
LINE_MIN_DIST = 4 / 600  # thickness VMAS gives lines and box edges
COLLISION_SLOP = 1e-3  # allowed overlap (pymunk's default 0.1 suits pixel worlds)
# Fraction of an overlap left after one second: 0 corrects it within the step. Bodies move
# by their pushed velocity before contacts are solved, and pymunk's default (0.9^60) lets
# a steady 0.7 N push sink 1.6 cm into a wall; with 0 it is about VMAS's spring overlap.
COLLISION_BIAS = 0.0

_STATE = pb.BodyFields.ANGLE | pb.BodyFields.POSITION | pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
_VEL = pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
_POS = pb.BodyFields.ANGLE | pb.BodyFields.POSITION

Builder = Callable[[pymunk.Space], list[pymunk.Body]]


class PhysicsBatch:
    """B structurally identical pymunk spaces with their dynamic bodies as arrays.

    :param num_envs: B.
    :param build: adds one world to a space and returns its dynamic bodies in a fixed
        order; static geometry goes on ``space.static_body``.
    :param dt: control period in seconds.
    :param substeps: pymunk steps per control step.
    :param gravity: world gravity, applied to every dynamic body as in VMAS.
    :param x_semidim: positions are clamped to ``[-x_semidim, x_semidim]`` (``None``: unbounded).
    :param y_semidim: the same along y.
    """

    def __init__(
        self,
        num_envs: int,
        build: Builder,
        *,
        dt: float = DT,
        substeps: int = 1,
        gravity: tuple[float, float] = (0.0, 0.0),
        x_semidim: float | None = None,
        y_semidim: float | None = None,
    ) -> None:
        self.num_envs, self.dt, self.substeps = num_envs, dt, substeps
        self._build = build
        self.spaces: list[pymunk.Space] = []
        self.bodies: list[list[pymunk.Body]] = []
        for _ in range(num_envs):
            space, bodies = self._new_space()
            self.spaces.append(space)
            self.bodies.append(bodies)
        self._fresh = np.zeros(num_envs, bool)
        K = len(self.bodies[0])
        self.n_bodies = K
        # pymunk's batch API walks every body of a space, the static body included (last),
        # so the buffers hold one record per body and the dynamic ones must come first.
        records = pb.Buffer()
        pb.get_space_bodies(self.spaces[0], pb.BodyFields.BODY_ID | _POS, records)
        ids = np.frombuffer(records.int_buf(), dtype=np.int64)
        if list(ids[:K]) != [body.id for body in self.bodies[0]]:
            raise RuntimeError("build() must add its returned dynamic bodies first, in order")
        R = self.n_records = len(ids)
        static_pose = np.frombuffer(records.float_buf(), dtype=np.float64).reshape(R, 3)
        # One record array read back in one copy per space; the named arrays are views of it.
        self._state = np.zeros((num_envs, R, 6))
        self._bind_views()
        #: force ``[B, K, 2]`` and torque ``[B, K]`` held over the next control step.
        self.force = np.zeros((num_envs, K, 2))
        self.torque = np.zeros((num_envs, K))
        #: per-body drag ``[B, K]``, VMAS's 0.25 unless a context changes it.
        self.drag = np.full((num_envs, K), DRAG)
        low = np.array([-np.inf if x_semidim is None else -x_semidim, -np.inf if y_semidim is None else -y_semidim])
        self._low, self._high = low, -low
        self._clamped = x_semidim is not None or y_semidim is not None
        self._vel_buf = np.zeros((num_envs, R, 3))
        self._gravity_vec = np.asarray(gravity, dtype=np.float64)
        #: inverse masses and moments ``[B, K]``, read from the bodies at each reset.
        self.inv_mass = np.zeros((num_envs, K))
        self.inv_moment = np.zeros((num_envs, K))
        self._pos_buf = np.tile(static_pose, (num_envs, 1, 1))
        self._bind_buffers()

    def _bind_views(self) -> None:
        K = self.n_bodies
        self.angle = self._state[:, :K, 0]  # [B, K]
        self.pos = self._state[:, :K, 1:3]  # [B, K, 2]
        self.vel = self._state[:, :K, 3:5]  # [B, K, 2]
        self.angvel = self._state[:, :K, 5]  # [B, K]

    def _bind_buffers(self) -> None:
        self._set_vel = [_bound(self._vel_buf[b]) for b in range(self.num_envs)]
        self._set_pos = [_bound(self._pos_buf[b]) for b in range(self.num_envs)]
        self._get = pb.Buffer()

    def __getstate__(self) -> dict[str, object]:
        # pymunk's batch buffers are cffi objects that do not pickle; spaces do.
        state = self.__dict__.copy()
        for key in ("_set_vel", "_set_pos", "_get", "angle", "pos", "vel", "angvel"):
            del state[key]
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._bind_views()
        self._bind_buffers()

    def _new_space(self) -> tuple[pymunk.Space, list[pymunk.Body]]:
        space = pymunk.Space()  # no pymunk gravity: PhysicsBatch.step applies it, as VMAS does
        space.collision_slop = COLLISION_SLOP
        space.collision_bias = COLLISION_BIAS
        return space, self._build(space)

    def _records(self, space: pymunk.Space) -> int:
        buf = pb.Buffer()
        pb.get_space_bodies(space, pb.BodyFields.ANGLE, buf)
        return len(np.frombuffer(buf.float_buf(), dtype=np.float64))

    # ------------------------------------------------------------------ reset
    def reset_env(self, b: int) -> list[pymunk.Body]:
        """Give env ``b`` a new space and return its bodies; call first in a task's reset.

        pymunk warm-starts contacts and joints from impulses cached in the space, so a
        reused space would carry the last episode into the next one: a fresh space makes
        an episode a pure function of its context.
        """
        self.spaces[b], self.bodies[b] = self._new_space()
        if self._records(self.spaces[b]) != self.n_records:
            raise RuntimeError(
                "build() must give every space the same bodies; pymunk lists the static body only "
                "while it has shapes, so add static geometry in build(), not at reset"
            )
        self._fresh[b] = True
        return self.bodies[b]

    def place(self, b: int, k: int, position: tuple[float, float], angle: float = 0.0) -> None:
        """Put body ``k`` of env ``b`` at rest at ``position`` and ``angle``."""
        body = self.bodies[b][k]
        body.position = (float(position[0]), float(position[1]))
        body.angle = float(angle)
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        body.force = (0.0, 0.0)
        body.torque = 0.0

    def sync(self, env_ids: NDArray[np.int64] | list[int]) -> None:
        """Refresh the arrays of ``env_ids`` from pymunk after a reset."""
        for b in env_ids:
            if not self._fresh[b]:
                raise RuntimeError(f"env {b} was reset without PhysicsBatch.reset_env({b}) first")
            self._fresh[b] = False
            self._read(int(b))
            bodies = self.bodies[b]
            self.inv_mass[b] = [1.0 / body.mass for body in bodies]
            self.inv_moment[b] = [0.0 if body.moment == float("inf") else 1.0 / body.moment for body in bodies]
        self.force[env_ids] = 0.0
        self.torque[env_ids] = 0.0

    # ------------------------------------------------------------------- step
    def step(self) -> None:
        """One control step of every env: drag, then ``substeps`` substeps under the held forces."""
        sub_dt = self.dt / self.substeps
        K, vel = self.n_bodies, self._vel_buf
        dv = (self.force * self.inv_mass[..., None] + self._gravity_vec) * sub_dt  # [B, K, 2]
        dw = self.torque * self.inv_moment * sub_dt  # [B, K]
        keep = 1.0 - self.drag
        vel[:, :K, :2] = self.vel * keep[..., None] + dv
        vel[:, :K, 2] = self.angvel * keep + dw
        for b, space in enumerate(self.spaces):
            for s in range(self.substeps):
                if s > 0:  # the contacts of the last substep changed the velocities
                    self._read_velocity(b)
                    vel[b, :K, :2] += dv[b]
                    vel[b, :K, 2] += dw[b]
                pb.set_space_bodies(space, _VEL, self._set_vel[b])
                space.step(sub_dt)
            self._read(b)
        if self._clamped:
            self._clamp()

    def _read_velocity(self, b: int) -> None:
        buf = self._get
        buf.clear()
        pb.get_space_bodies(self.spaces[b], _VEL, buf)
        rec = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(self.n_records, 3)
        self._vel_buf[b, : self.n_bodies] = rec[: self.n_bodies]

    def _read(self, b: int) -> None:
        buf = self._get
        buf.clear()
        pb.get_space_bodies(self.spaces[b], _STATE, buf)
        self._state[b] = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(self.n_records, 6)

    def _clamp(self) -> None:
        clipped = np.clip(self.pos, self._low, self._high)
        out = np.flatnonzero((clipped != self.pos).any(axis=(1, 2)))
        if out.size == 0:
            return
        self.pos[out] = clipped[out]
        K = self.n_bodies
        self._pos_buf[out, :K, 0] = self.angle[out]
        self._pos_buf[out, :K, 1:] = clipped[out]
        for b in out:  # dynamic shapes are re-indexed by pymunk at the next step
            pb.set_space_bodies(self.spaces[b], _POS, self._set_pos[b])


def _bound(arr: NDArray[np.float64]) -> pb.Buffer:
    buf = pb.Buffer()
    buf.set_float_buf(arr.reshape(-1))
    return buf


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
