"""The reference engine: one pymunk space per env, stepped env by env (the engine before issue 27).

:class:`ReferencePhysicsBatch` is what :class:`cmarl_envs.physics._pymunk.PhysicsBatch` was
until the envs were batched into shared spaces: every env its own ``pymunk.Space`` (default
bounding-box tree), a fresh space built at each reset, and one loop over the spaces per
step. It is kept, as ``cmarl_envs/skirmish/sim_reference.py`` is for the skirmish, so that
``tests/cmarl_envs/physics/test_engine_equivalence.py`` can hold the batched engine to it.
The integration rule is documented in :mod:`cmarl_envs.physics._pymunk`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pymunk
from numpy.typing import NDArray

from cmarl_envs.physics._shapes import COLLISION_BIAS, COLLISION_SLOP, DRAG, DT, Builder, check_engine_args
from cmarl_envs.physics._space_io import SpaceIO, record_ids, record_poses


class ReferencePhysicsBatch:
    """B structurally identical pymunk spaces with their dynamic bodies as arrays.

    Same constructor and interface as :class:`cmarl_envs.physics._pymunk.PhysicsBatch`.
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
        check_engine_args(num_envs, dt, substeps)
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
        ids = record_ids(self.spaces[0])
        if list(ids[:K]) != [body.id for body in self.bodies[0]]:
            raise RuntimeError("build() must add its returned dynamic bodies first, in order")
        R = self.n_records = len(ids)
        static_pose = record_poses(self.spaces[0])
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
        self._io = [self._space_io(b) for b in range(self.num_envs)]

    def _bind_views(self) -> None:
        K = self.n_bodies
        self.angle = self._state[:, :K, 0]  # [B, K]
        self.pos = self._state[:, :K, 1:3]  # [B, K, 2]
        self.vel = self._state[:, :K, 3:5]  # [B, K, 2]
        self.angvel = self._state[:, :K, 5]  # [B, K]

    def _space_io(self, b: int) -> SpaceIO:
        return SpaceIO(self.spaces[b], self._vel_buf[b], self._force_buf[b], self._pos_buf[b])

    def _new_space(self) -> tuple[pymunk.Space, list[pymunk.Body]]:
        space = pymunk.Space()  # no pymunk gravity: step applies it, as VMAS does
        space.collision_slop = COLLISION_SLOP
        space.collision_bias = COLLISION_BIAS
        return space, self._build(space, space.static_body)

    # ------------------------------------------------------------------ reset
    def reset_env(self, b: int) -> list[pymunk.Body]:
        """Give env ``b`` a new space and return its bodies; call first in a task's reset.

        pymunk warm-starts contacts and joints from impulses cached in the space, so a
        reused space would carry the last episode into the next one: a fresh space makes
        an episode a pure function of its context.
        """
        self.spaces[b], self.bodies[b] = self._new_space()
        self._io[b] = self._space_io(b)
        if len(record_ids(self.spaces[b])) != self.n_records:
            raise RuntimeError(
                "build() must give every space the same bodies; pymunk lists the static body only "
                "while it has shapes, so add static geometry in build(), not at reset"
            )
        self._fresh[b] = True
        return self.bodies[b]

    def reset_envs(self, env_ids: NDArray[np.int64]) -> None:
        """:meth:`reset_env` for each of ``env_ids``."""
        for b in env_ids:
            self.reset_env(int(b))

    def set_masses(self, env_ids: NDArray[np.int64], masses: NDArray[np.float64]) -> None:
        """``body.mass = m`` for every dynamic body of ``env_ids`` (``masses`` ``[E, K]``, or ``[E, 1]``)."""
        masses = np.broadcast_to(np.asarray(masses, np.float64), (len(env_ids), self.n_bodies))
        for b, row in zip(env_ids, masses):
            for body, m in zip(self.bodies[int(b)], row):
                body.mass = float(m)

    def place_all(
        self, env_ids: NDArray[np.int64], positions: NDArray[np.float64], angles: NDArray[np.float64] | float = 0.0
    ) -> None:
        """:meth:`place` for every dynamic body of ``env_ids``."""
        shape = (len(env_ids), self.n_bodies)
        positions = np.broadcast_to(np.asarray(positions, np.float64), (*shape, 2))
        angles = np.broadcast_to(np.asarray(angles, np.float64), shape)
        for row, b in enumerate(env_ids):
            for k in range(self.n_bodies):
                self.place(int(b), k, positions[row, k], angles[row, k])

    def select_static(self, b: int, keep: Sequence[bool] | NDArray[np.bool_]) -> None:
        """Keep only the static shapes of env ``b`` flagged in ``keep`` (in build order); call after ``reset_env``."""
        space = self.spaces[b]
        shapes = self.static_shapes(b)
        if len(keep) != len(shapes):
            raise ValueError(f"keep has {len(keep)} flags; env {b} has {len(shapes)} static shapes")
        drop = [shape for shape, k in zip(shapes, keep) if not k]
        if drop:
            space.remove(*drop)
        self._io[b] = self._space_io(b)
        if len(record_ids(space)) != self.n_records:
            raise RuntimeError("select_static must leave env b at least one static shape")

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
            self._io[int(b)].read(self._state[b])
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

    # ---------------------------------------------------------------- drawing
    def env_shapes(self, b: int) -> list[pymunk.Shape]:
        """Every shape of env ``b`` in its space."""
        return list(self.spaces[b].shapes)

    def env_constraints(self, b: int) -> list[pymunk.Constraint]:
        """Every constraint of env ``b``."""
        return list(self.spaces[b].constraints)

    def static_shapes(self, b: int) -> list[pymunk.Shape]:
        """Env ``b``'s static shapes that collide, in build order."""
        return [s for s in self.spaces[b].shapes if s.body.body_type == pymunk.Body.STATIC]
