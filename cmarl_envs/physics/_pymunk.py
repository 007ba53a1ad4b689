"""B pymunk spaces stepped with VMAS's integration rule, read and written as arrays.

VMAS (``vmas/simulator/core.py``) applies drag once per control step, at the first
substep (``v <- v * (1 - drag)``), then integrates ``v <- v + (F/m + g) * sub_dt`` and
then ``x <- x + v * sub_dt`` per substep (semi-implicit Euler), and clamps positions to
the world's semidims.

pymunk's own step integrates positions *before* velocities (``x += v dt`` with the
previous velocity, then ``v += F/m dt``), which would lag VMAS by one step of
acceleration. :class:`PhysicsBatch` therefore writes the first substep's velocity
itself, ``(1 - drag) v + (F/m + g) sub_dt``, with pymunk's batch API (one call per space,
not per body), and lets pymunk move the bodies and resolve contacts. pymunk's velocity
update at the end of each substep (``v += f/m sub_dt``, with the held force plus ``m g``
written before every substep but the last, and no gravity or damping of pymunk's own)
then gives the next substep its VMAS velocity. The state is read back in one call per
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

try:  # pymunk's compiled module, for the direct calls of _SpaceIO
    from pymunk._chipmunk import ffi as _ffi
    from pymunk._chipmunk import lib as _lib

    _C: tuple[object, object] | None = (_ffi, _lib)
except ImportError:  # pragma: no cover - another pymunk layout: use the public API
    _C = None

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
_FORCE = pb.BodyFields.FORCE | pb.BodyFields.TORQUE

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
        self._force_buf = np.zeros((num_envs, R, 3))
        self._gravity_vec = np.asarray(gravity, dtype=np.float64)
        #: inverse masses and moments ``[B, K]``, read from the bodies at each reset.
        self.mass = np.ones((num_envs, K))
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
        self._io = [self._space_io(b) for b in range(self.num_envs)]

    def _space_io(self, b: int) -> _SpaceIO:
        return _SpaceIO(self.spaces[b], self._vel_buf[b], self._force_buf[b], self._pos_buf[b])

    def __getstate__(self) -> dict[str, object]:
        # pymunk's batch buffers are cffi objects that do not pickle; spaces do.
        state = self.__dict__.copy()
        for key in ("_io", "angle", "pos", "vel", "angvel"):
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
        self._io[b] = self._space_io(b)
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
            self.mass[b] = [body.mass for body in bodies]
            self.inv_mass[b] = 1.0 / self.mass[b]
            self.inv_moment[b] = [0.0 if body.moment == float("inf") else 1.0 / body.moment for body in bodies]
        self.force[env_ids] = 0.0
        self.torque[env_ids] = 0.0

    # ------------------------------------------------------------------- step
    def step(self) -> None:
        """One control step of every env: drag, then ``substeps`` substeps under the held forces."""
        S, K = self.substeps, self.n_bodies
        sub_dt = self.dt / S
        accel = self.force * self.inv_mass[..., None] + self._gravity_vec  # [B, K, 2]
        keep = 1.0 - self.drag
        vel = self._vel_buf
        vel[:, :K, :2] = self.vel * keep[..., None] + accel * sub_dt
        vel[:, :K, 2] = self.angvel * keep + self.torque * self.inv_moment * sub_dt
        if S > 1:
            # pymunk adds f/m sub_dt to v at the end of a substep, after moving the bodies:
            # that is the velocity of the next substep, so substeps 1.. need only the force.
            self._force_buf[:, :K, :2] = self.force + self.mass[..., None] * self._gravity_vec
            self._force_buf[:, :K, 2] = self.torque
        for b, io in enumerate(self._io):
            io.set_velocity()
            for s in range(S):
                if s < S - 1:  # pymunk zeroes forces after every step
                    io.set_force()
                io.step(sub_dt)
            io.read(self._state[b])
        if self._clamped:
            self._clamp()

    def _read(self, b: int) -> None:
        self._io[b].read(self._state[b])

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
            self._io[b].set_pose()


class _SpaceIO:
    """Array I/O and stepping of one space through pymunk's C batch iterators.

    pymunk's Python wrappers (``pymunk.batch.set_space_bodies``, ``Space.step``) build cffi
    structs and check callbacks on every call, several microseconds each; calling the same
    C functions with structs built once is about five times cheaper per env-step. Where
    pymunk's internals differ (another major version), the public API is used instead.
    Nothing is added to or removed from a space while it steps, so ``Space.step``'s
    post-step bookkeeping has nothing to do.

    :param vel: ``[R, 3]`` velocity records to write (vx, vy, angular velocity).
    :param force: ``[R, 3]`` force records to write (fx, fy, torque).
    :param pose: ``[R, 3]`` pose records to write (angle, x, y).
    """

    def __init__(
        self, space: pymunk.Space, vel: NDArray[np.float64], force: NDArray[np.float64], pose: NDArray[np.float64]
    ) -> None:
        self.space = space
        self._buffers = {key: _bound(arr) for key, arr in (("vel", vel), ("force", force), ("pose", pose))}
        self._get = pb.Buffer()
        self._fast = _C is not None and hasattr(space, "_space") and hasattr(self._get, "_float_arr")
        if self._fast:
            ffi, lib = _C
            self._ptr = space._space
            self._setter = ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched")
            self._getter = ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")
            self._data = {
                key: _batched(ffi, self._buffers[key], fields)
                for key, fields in (("vel", _VEL), ("force", _FORCE), ("pose", _POS))
            }
            self._get_data = _batched(ffi, self._get, _STATE)
            self._view_ptr: object = None
            self._view: NDArray[np.float64] | None = None

    def _set(self, key: str, fields: pb.BodyFields) -> None:
        if self._fast:
            self._buffers[key]._float_arr.num = 0  # the setter reads from the start
            _C[1].cpSpaceEachBody(self._ptr, self._setter, self._data[key])
        else:
            pb.set_space_bodies(self.space, fields, self._buffers[key])

    def set_velocity(self) -> None:
        """Write the velocity records."""
        self._set("vel", _VEL)

    def set_force(self) -> None:
        """Write the force records (pymunk clears forces after each step)."""
        self._set("force", _FORCE)

    def set_pose(self) -> None:
        """Write the pose records."""
        self._set("pose", _POS)

    def step(self, dt: float) -> None:
        """Advance the space by ``dt``."""
        if self._fast:
            _C[1].cpSpaceStep(self._ptr, dt)
        else:
            self.space.step(dt)

    def read(self, out: NDArray[np.float64]) -> None:
        """Read (angle, x, y, vx, vy, angular velocity) of every body into ``out`` ``[R, 6]``."""
        if not self._fast:
            self._get.clear()
            pb.get_space_bodies(self.space, _STATE, self._get)
            out[:] = np.frombuffer(self._get.float_buf(), dtype=np.float64).reshape(out.shape)
            return
        records = self._get._float_arr
        records.num = 0
        _C[1].cpSpaceEachBody(self._ptr, self._getter, self._get_data)
        if records.arr != self._view_ptr:  # pymunk grew its array: look at the new one
            ffi = _C[0]
            self._view_ptr = records.arr
            self._view = np.frombuffer(ffi.buffer(records.arr, out.size * 8), dtype=np.float64).reshape(out.shape)
        out[:] = self._view


def _bound(arr: NDArray[np.float64]) -> pb.Buffer:
    buf = pb.Buffer()
    buf.set_float_buf(arr.reshape(-1))
    return buf


def _batched(ffi: object, buf: pb.Buffer, fields: pb.BodyFields) -> object:
    data = ffi.new("pmBatchedData *")
    data.fields = fields.value
    data.floatArray = buf._float_arr
    data.intArray = buf._int_arr
    return data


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
