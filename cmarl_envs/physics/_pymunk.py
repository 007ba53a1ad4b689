"""B pymunk worlds stepped with VMAS's integration rule, read and written as arrays.

VMAS (``vmas/simulator/core.py``) applies drag once per control step, at the first
substep (``v <- v * (1 - drag)``), then integrates ``v <- v + (F/m + g) * sub_dt`` and
then ``x <- x + v * sub_dt`` per substep (semi-implicit Euler), and clamps positions to
the world's semidims.

pymunk's own step integrates positions *before* velocities (``x += v dt`` with the
previous velocity, then ``v += F/m dt``), which would lag VMAS by one step of
acceleration. :class:`PhysicsBatch` therefore writes the first substep's velocity
itself, ``(1 - drag) v + (F/m + g) sub_dt``, with pymunk's batch API, and lets pymunk
move the bodies and resolve contacts. pymunk's velocity update at the end of each substep
(``v += f/m sub_dt``, with the held force plus ``m g`` written before every substep but
the last, and no gravity or damping of pymunk's own) then gives the next substep its VMAS
velocity. Without contacts this is VMAS's integration exactly; terminal speed under a
constant force is VMAS's ``(F/m) * dt / drag``.

What differs: pymunk resolves contacts with rigid impulses where VMAS uses soft springs
(``collision_force * softplus(penetration)``), so bodies overlap at most by
``collision_slop`` instead of a force-dependent few millimetres, and a contact changes a
body's velocity at the end of a substep rather than through the substep's force.

**Layout (issue 27).** A world with shapes or joints gets a pymunk space of its own, as
in the reference engine (:mod:`cmarl_envs.physics._pymunk_reference`): envs cannot touch
because no Chipmunk object (arbiter, joint, index) spans two spaces. A world without
shapes or joints (dispersion) puts every env in one space: a body without shapes never
gets an arbiter, so those bodies only share the space's loop. Sharing a space between
worlds with shapes was measured and dropped: the contact solver (Gauss-Seidel) visits an
env's contacts in the order its broad phase finds them, so a shared space changes every
contact-rich trajectory in the last bits at once (and chaotically after 5 to 30 steps),
and its spatial hash made Chipmunk's step 1.3 to 2.8 times dearer than a small
bounding-box tree per env (``docs/benchmarks.md``).

**Steps.** Velocities, forces and poses of all envs are computed as ``[B, K]`` arrays and
packed into one record buffer; one loop then calls pymunk's C batch iterators and
``cpSpaceStep`` directly, space after space, all writing or reading one shared buffer
(pymunk's iterators keep a cursor): per space a write and a ``cpSpaceStep`` per substep and
one read, and no Python work per body. The loop over the spaces is the one Python loop
over envs in a step; its own cost is about 0.02 µs per env (docs/benchmarks.md).

**Resets reuse the space.** A fresh space per episode is what makes an episode a pure
function of its context (pymunk warm-starts contacts from impulses cached in the space,
and joints from theirs), and building it cost about a millisecond. Reset instead puts
the space back into the state its first build left it in: every shape is removed
(Chipmunk drops a removed shape's cached arbiters and its bounding-box tree leaves and
pairs), the bodies go back to their build pose at rest, with their bias velocities
(pymunk's overlap correction, carried to the next position update) cleared, shape
geometry back to what was built, every shape is added again in build order with its old
hash id (the tree is rebuilt by the same inserts as at build), joints are initialised
again in place (a joint keeps its accumulated impulse), and the space's last time step is
cleared. The task then sets masses, lengths and poses as it would on a fresh build, and
the episode is the reference engine's bit for bit (``tests/cmarl_envs/physics/``).

What a builder and a task may do, for that to hold: dynamic shapes are circles and
segments, joints are pivot joints, static geometry is never changed (only removed, by
``select_static``), and a segment whose endpoints a task changes is set again at every
reset (balance and wheel do): restoring it turns its normal by pi, as the task's own
change does (Chipmunk's constructor and ``cpSegmentShapeSetEndpoints`` differ there).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import pymunk
import pymunk.batch as pb
from numpy.typing import NDArray

from cmarl_envs.physics._shapes import (
    COLLISION_BIAS,
    COLLISION_SLOP,
    DRAG,
    DT,
    LINE_MIN_DIST,
    Builder,
    box_shape,
    check_engine_args,
    circle,
    segment_shape,
    set_mass,
)
from cmarl_envs.physics._space_io import FORCE, POSE, STATE, VEL, C, record_ids, record_poses

__all__ = [
    "COLLISION_BIAS",
    "COLLISION_SLOP",
    "DRAG",
    "DT",
    "LINE_MIN_DIST",
    "Builder",
    "PhysicsBatch",
    "box_shape",
    "circle",
    "segment_shape",
    "set_mass",
]


class PhysicsBatch:
    """B structurally identical worlds with their dynamic bodies as ``[B, K]`` arrays.

    :param num_envs: B.
    :param build: ``build(space, static_body)`` adds one world and returns its dynamic bodies
        in a fixed order (added first, in that order); static geometry goes on ``static_body``.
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
        check_engine_args(num_envs, dt, substeps)
        if C is None:  # pragma: no cover - a pymunk without its cffi module
            raise RuntimeError("PhysicsBatch calls pymunk's compiled module (pymunk._chipmunk), which is missing")
        self.num_envs, self.dt, self.substeps = num_envs, dt, substeps
        probe = pymunk.Space()
        K = self.n_bodies = len(build(probe, probe.static_body))
        #: whether all envs share one space: only when nothing in a world can touch anything.
        self.shared = not probe.shapes and not probe.constraints
        self.bodies: list[list[pymunk.Body]] = []
        self._worlds: list[_World] = []
        self.spaces: list[pymunk.Space] = []
        if self.shared:
            space = _new_space()
            for _ in range(num_envs):
                self.bodies.append(self._checked(build(space, space.static_body)))
            self.spaces.append(space)
            self._space_of = np.zeros(num_envs, np.int64)
        else:
            for _ in range(num_envs):
                space = _new_space()
                self.bodies.append(self._checked(build(space, space.static_body)))
                self._worlds.append(_World(space, self.bodies[-1]))
                self.spaces.append(space)
            self._space_of = np.arange(num_envs)
        self._fresh = np.zeros(num_envs, bool)
        #: seconds spent in each part of ``step`` (records computed, C calls, read, clamp) when a
        #: dict (benchmarks/physics_throughput.py sets it); ``None``: not timed.
        self.timings: dict[str, float] | None = None
        #: (angle, x, y, vx, vy, angular velocity) of every dynamic body ``[B, K, 6]``; the
        #: named arrays (angle, pos, vel, angvel) are views of it.
        self._state = np.zeros((num_envs, K, 6))
        self._bind_records()
        #: force ``[B, K, 2]`` and torque ``[B, K]`` held over the next control step.
        self.force = np.zeros((num_envs, K, 2))
        self.torque = np.zeros((num_envs, K))
        #: per-body drag ``[B, K]``, VMAS's 0.25 unless a context changes it.
        self.drag = np.full((num_envs, K), DRAG)
        low = np.array([-np.inf if x_semidim is None else -x_semidim, -np.inf if y_semidim is None else -y_semidim])
        self._low, self._high = low, -low
        self._clamped = x_semidim is not None or y_semidim is not None
        self._gravity_vec = np.asarray(gravity, dtype=np.float64)
        #: masses, inverse masses and inverse moments ``[B, K]``, read from the bodies at each reset.
        self.mass = np.ones((num_envs, K))
        self.inv_mass = np.zeros((num_envs, K))
        self.inv_moment = np.zeros((num_envs, K))
        self._read_all()
        #: (angle, x, y) of every body as built, and as placed for the next ``sync``.
        self._build_pose = self._state[..., :3].copy()
        self._placed = self._build_pose.copy()

    def _checked(self, bodies: list[pymunk.Body]) -> list[pymunk.Body]:
        if len(bodies) != self.n_bodies:
            raise RuntimeError(f"build() returned {len(bodies)} bodies, and {self.n_bodies} for the probe world")
        return bodies

    def _bind_records(self) -> None:
        """One record buffer for all spaces, in loop order; each space's dynamic bodies come first."""
        K = self.n_bodies
        counts, poses, start = [], [], 0
        envs_of = [np.flatnonzero(self._space_of == i) for i in range(len(self.spaces))]
        for space, envs in zip(self.spaces, envs_of):
            ids = record_ids(space)
            if list(ids[: envs.size * K]) != [body.id for b in envs for body in self.bodies[b]]:
                raise RuntimeError("build() must add its returned dynamic bodies first, in order")
            counts.append(len(ids))
            poses.append(record_poses(space))
            start += len(ids)
        self._counts = np.array(counts)
        self._offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])  # first record of each space
        if not self.shared and len(set(counts)) != 1:
            raise RuntimeError("build() must give every env's space the same bodies")
        self._vel_rec = np.zeros((start, 3))
        self._force_rec = np.zeros((start, 3))
        self._pose_rec = np.concatenate(poses)  # static bodies keep their build pose
        self._n_records = start
        self._starts = (3 * self._offsets).tolist()  # each space's first float in a 3-wide record buffer
        self._pending: list[int] = []  # spaces whose clamped poses step writes first
        self._bind_io()

    def _bind_io(self) -> None:
        """The C-side handles on the spaces and the record arrays (rebuilt after unpickling)."""
        ffi, lib = C
        self._ptrs = [space._space for space in self.spaces]
        self._setter = ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched")
        self._getter = ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")
        self._body_ptrs = [body._body for bodies in self.bodies for body in bodies]  # [B * K], env-major
        B, K = self.num_envs, self.n_bodies
        self._scratch = (np.empty((B, K, 2)), np.empty((B, K, 2)), np.empty((B, K)), np.empty((B, K)))
        self._vel_io = _Records(self._vel_rec, VEL)
        self._force_io = _Records(self._force_rec, FORCE)
        self._pose_io = _Records(self._pose_rec, POSE)
        self._get_io = _Records(np.zeros((self._n_records, 6)), STATE, slack=2)
        # [B, K, width] views of the dynamic records: every space holds the same records
        # (one env each, or all envs' bodies first), so a reshape finds them without a gather.
        self._vel_dyn = self._dynamic(self._vel_rec)
        self._force_dyn = self._dynamic(self._force_rec)
        self._pose_dyn = self._dynamic(self._pose_rec)
        self._get_dyn = self._dynamic(self._get_io.records)
        self.angle = self._state[..., 0]  # [B, K]
        self.pos = self._state[..., 1:3]  # [B, K, 2]
        self.vel = self._state[..., 3:5]  # [B, K, 2]
        self.angvel = self._state[..., 5]  # [B, K]

    #: what __getstate__ leaves out: cffi handles (they do not pickle) and views (rebound).
    _UNPICKLED = (
        "_ptrs",
        "_setter",
        "_getter",
        "_body_ptrs",
        "_scratch",
        "_vel_io",
        "_force_io",
        "_pose_io",
        "_get_io",
        "_vel_dyn",
        "_force_dyn",
        "_pose_dyn",
        "_get_dyn",
        "angle",
        "pos",
        "vel",
        "angvel",
    )

    def __getstate__(self) -> dict[str, object]:
        # pymunk pickles its spaces; the C handles on them are rebound by __setstate__.
        self.flush()
        return {k: v for k, v in self.__dict__.items() if k not in self._UNPICKLED}

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._bind_io()

    def _dynamic(self, records: NDArray[np.float64]) -> NDArray[np.float64]:
        """The ``[B, K, width]`` view of the dynamic bodies' rows of a record array."""
        B, K, width = self.num_envs, self.n_bodies, records.shape[1]
        per_env = K if self.shared else int(self._counts[0])  # a shared space lists its dynamic bodies first
        return records[: B * per_env].reshape(B, per_env, width)[:, :K]

    # ------------------------------------------------------------------ reset
    def reset_env(self, b: int) -> list[pymunk.Body]:
        """Put env ``b``'s space back as its build left it and return its bodies; call first in a reset.

        Then set masses and shapes and ``place`` every body, as on a freshly built world.
        """
        if not self.shared:
            self._worlds[b].rebuild()
        self._placed[b] = self._build_pose[b]
        self._fresh[b] = True
        return self.bodies[b]

    def reset_envs(self, env_ids: NDArray[np.int64]) -> None:
        """:meth:`reset_env` for many envs at once; then :meth:`set_masses`, :meth:`place_all` and ``sync``."""
        env_ids = np.asarray(env_ids, np.int64)
        if not self.shared:
            for b in env_ids.tolist():
                self._worlds[b].rebuild()
        self._placed[env_ids] = self._build_pose[env_ids]
        self._fresh[env_ids] = True

    def set_masses(self, env_ids: NDArray[np.int64], masses: NDArray[np.float64]) -> None:
        """Set the masses ``[E, K]`` of every dynamic body of ``env_ids`` (``body.mass = m`` for each, by
        pymunk's own setter function without its Python property); read back by ``sync``."""
        env_ids = np.asarray(env_ids, np.int64)
        masses = np.broadcast_to(np.asarray(masses, np.float64), (env_ids.size, self.n_bodies))
        if not ((masses > 0.0) & (masses < np.inf)).all():
            raise ValueError(f"masses {masses.tolist()}: dynamic bodies need a finite mass > 0")
        set_mass, ptrs, K = C[1].cpBodySetMass, self._body_ptrs, self.n_bodies
        for first, row in zip((env_ids * K).tolist(), masses.tolist()):
            for k, m in enumerate(row):
                set_mass(ptrs[first + k], m)

    def place_all(
        self, env_ids: NDArray[np.int64], positions: NDArray[np.float64], angles: NDArray[np.float64] | float = 0.0
    ) -> None:
        """:meth:`place` every dynamic body of ``env_ids``: ``positions`` ``[E, K, 2]``, ``angles`` ``[E, K]``."""
        env_ids = np.asarray(env_ids, np.int64)
        if not self._fresh[env_ids].all():
            b = int(env_ids[~self._fresh[env_ids]][0])
            raise RuntimeError(f"place_all at env {b} outside a reset: call reset_envs first, sync after")
        self._placed[env_ids, :, 0] = angles
        self._placed[env_ids, :, 1:] = positions

    def select_static(self, b: int, keep: Sequence[bool] | NDArray[np.bool_]) -> None:
        """Remove the static shapes of env ``b`` not flagged in ``keep`` (in build order); call after ``reset_env``."""
        if self.shared:
            raise RuntimeError("a world without shapes has no static shapes to select")
        self._worlds[b].select_static(np.asarray(keep, bool))

    def place(self, b: int, k: int, position: tuple[float, float], angle: float = 0.0) -> None:
        """Put body ``k`` of env ``b`` at rest at ``position`` and ``angle`` (written to pymunk by ``sync``)."""
        if not self._fresh[b]:
            raise RuntimeError(f"place({b}, {k}, ...) outside a reset: call reset_env({b}) first, sync after")
        self._placed[b, k] = (angle, position[0], position[1])

    def sync(self, env_ids: NDArray[np.int64] | list[int]) -> None:
        """Write the placed bodies of ``env_ids`` to pymunk, at rest, and refresh the arrays after a reset."""
        env_ids = np.asarray(env_ids, np.int64)
        stale = env_ids[~self._fresh[env_ids]]
        if stale.size:
            raise RuntimeError(f"env {stale[0]} was reset without PhysicsBatch.reset_env({stale[0]}) first")
        self._fresh[env_ids] = False
        if self.shared:  # the writes cover every body of the space: the others keep their state
            self._pose_dyn[:] = self._state[..., :3]
            self._vel_dyn[:] = self._state[..., 3:]
        self._pose_dyn[env_ids] = self._placed[env_ids]
        self._vel_dyn[env_ids] = 0.0
        self._force_dyn[env_ids] = 0.0
        each, setter, getter = C[1].cpSpaceEachBody, self._setter, self._getter
        spaces = np.unique(self._space_of[env_ids]).tolist()
        for i in spaces:  # the whole space's poses: a clamp pending there is written too
            for io in (self._pose_io, self._vel_io, self._force_io):
                io.rewind().num = self._starts[i]
                each(self._ptrs[i], setter, io.data)
        synced = set(spaces)
        self._pending = [i for i in self._pending if i not in synced]
        for i in spaces:
            self._get_io.rewind().num = 2 * self._starts[i]  # 6-wide records
            each(self._ptrs[i], getter, self._get_io.data)
        self._get_io.check()
        self._state[env_ids] = self._get_dyn[env_ids]
        lib, ptrs, K = C[1], self._body_ptrs, self.n_bodies
        rows = [ptrs[first : first + K] for first in (env_ids * K).tolist()]
        mass = np.array([[lib.cpBodyGetMass(p) for p in row] for row in rows]).reshape(env_ids.size, K)
        moment = np.array([[lib.cpBodyGetMoment(p) for p in row] for row in rows]).reshape(env_ids.size, K)
        self.mass[env_ids] = mass
        self.inv_mass[env_ids] = 1.0 / mass
        self.inv_moment[env_ids] = 1.0 / moment  # 0 for an infinite moment (a body that cannot turn)
        self.force[env_ids] = 0.0
        self.torque[env_ids] = 0.0

    # ------------------------------------------------------------------- step
    def step(self) -> None:
        """One control step of every env: drag, then ``substeps`` substeps under the held forces."""
        clock = time.perf_counter if self.timings is not None else None
        t0 = clock() if clock else 0.0
        S = self.substeps
        sub_dt = self.dt / S
        # v' = v (1 - drag) + (f / m + g) dt, w' = w (1 - drag) + t / I dt, in scratch arrays: at large B
        # a fresh temporary per operation costs more in page faults than the arithmetic.
        accel, moved, keep, turn = self._scratch
        np.multiply(self.force, self.inv_mass[..., None], out=accel)
        np.add(accel, self._gravity_vec, out=accel)  # [B, K, 2]
        np.subtract(1.0, self.drag, out=keep)
        np.multiply(self.vel, keep[..., None], out=moved)
        np.multiply(accel, sub_dt, out=accel)
        np.add(moved, accel, out=self._vel_dyn[..., :2])
        np.multiply(self.torque, self.inv_moment, out=turn)
        np.multiply(turn, sub_dt, out=turn)
        np.multiply(self.angvel, keep, out=keep)
        np.add(keep, turn, out=self._vel_dyn[..., 2])
        lib = C[1]
        each, space_step, setter, getter = lib.cpSpaceEachBody, lib.cpSpaceStep, self._setter, self._getter
        vel, vel_data = self._vel_io.rewind(), self._vel_io.data
        self._get_io.rewind()
        get_data = self._get_io.data
        if S > 1:
            # pymunk adds f/m sub_dt to v at the end of a substep, after moving the bodies:
            # that is the velocity of the next substep, so substeps 1.. need only the force.
            self._force_dyn[..., :2] = self.force + self.mass[..., None] * self._gravity_vec
            self._force_dyn[..., 2] = self.torque
        force, force_data = self._force_io.rewind(), self._force_io.data
        pose, pose_data = self._pose_io.rewind(), self._pose_io.data
        pending, self._pending = self._pending, []
        t1 = clock() if clock else 0.0
        # One pass per space, so that its data is still in cache for the next call: the last
        # step's clamp (deferred to here), the velocity, the substeps, the read.
        for i in pending:
            pose.num = self._starts[i]
            each(self._ptrs[i], setter, pose_data)
        if S == 1:
            for ptr in self._ptrs:
                each(ptr, setter, vel_data)
                space_step(ptr, sub_dt)
                each(ptr, getter, get_data)
        else:
            for ptr, start in zip(self._ptrs, self._starts):
                each(ptr, setter, vel_data)
                for _ in range(S - 1):  # pymunk zeroes forces after every step
                    force.num = start
                    each(ptr, setter, force_data)
                    space_step(ptr, sub_dt)
                space_step(ptr, sub_dt)
                each(ptr, getter, get_data)
        del vel, force, pose
        t2 = clock() if clock else 0.0
        self._get_io.check()
        self._state[:] = self._get_dyn
        t3 = clock() if clock else 0.0
        if self._clamped:
            self._clamp()
        if clock:
            parts = {"records": t1 - t0, "C calls": t2 - t1, "read": t3 - t2, "clamp": clock() - t3}
            for key, seconds in parts.items():
                self.timings[key] = self.timings.get(key, 0.0) + seconds

    def flush(self) -> None:
        """Write the last clamp to pymunk now (``step`` does it on its way); for reading pymunk's bodies."""
        each, setter, pose = C[1].cpSpaceEachBody, self._setter, self._pose_io
        for i in self._pending:
            pose.rewind().num = self._starts[i]
            each(self._ptrs[i], setter, pose.data)
        self._pending = []

    def _read_all(self) -> None:
        """Read every body of every space into the state arrays: one C call per space."""
        each, getter, data = C[1].cpSpaceEachBody, self._getter, self._get_io.data
        self._get_io.rewind()
        for ptr in self._ptrs:
            each(ptr, getter, data)
        self._get_io.check()
        self._state[:] = self._get_dyn

    def _clamp(self) -> None:
        # Per axis on the [B * K] strided columns: 1-D reductions and clips are several times
        # cheaper than the same on the [B, K, 2] view. NaN fails every compare: it counts as
        # moved and is written back as it is, as np.clip leaves it.
        records = self._state.reshape(-1, 6)  # (angle, x, y, vx, vy, w) of every body
        columns = (records[:, 1], records[:, 2])
        bounds = list(zip(self._low.tolist(), self._high.tolist()))
        if all(col.min() >= lo and col.max() <= hi for col, (lo, hi) in zip(columns, bounds)):
            return
        if self.shared:
            self._pending = [0]
        else:
            moved = np.zeros(columns[0].size, bool)
            for col, (lo, hi) in zip(columns, bounds):
                moved |= ~((col >= lo) & (col <= hi))
            self._pending = np.unique(self._space_of[np.flatnonzero(moved) // self.n_bodies]).tolist()
        for col, (lo, hi) in zip(columns, bounds):
            np.clip(col, lo, hi, out=col)
        # Written at the start of the next step, with the space's data in cache (or by flush).
        self._pose_dyn[:] = self._state[..., :3]

    # ---------------------------------------------------------------- drawing
    def env_shapes(self, b: int) -> list[pymunk.Shape]:
        """Every shape of env ``b`` in its space."""
        return [] if self.shared else list(self.spaces[b].shapes)

    def env_constraints(self, b: int) -> list[pymunk.Constraint]:
        """Every constraint of env ``b``."""
        return [] if self.shared else list(self.spaces[b].constraints)

    def static_shapes(self, b: int) -> list[pymunk.Shape]:
        """Env ``b``'s static shapes in its space, in build order."""
        return [s for s in self.env_shapes(b) if s.body.body_type == pymunk.Body.STATIC]


def _new_space() -> pymunk.Space:
    space = pymunk.Space()  # no pymunk gravity: PhysicsBatch.step applies it, as VMAS does
    space.collision_slop = COLLISION_SLOP
    space.collision_bias = COLLISION_BIAS
    return space


class _Records:
    """A pymunk batch buffer over a numpy record array: ``num`` is the C iterators' cursor.

    pymunk's getter appends and grows its array when it comes within two floats of the end,
    so ``slack`` spare records keep it inside the numpy array (``check`` verifies).
    """

    def __init__(self, records: NDArray[np.float64], fields: pb.BodyFields, slack: int = 0) -> None:
        self.records = np.zeros((records.shape[0] + slack, records.shape[1])) if slack else records
        self.buffer = pb.Buffer()
        self.buffer.set_float_buf(self.records.reshape(-1))
        self._arr = self.buffer._float_arr.arr
        self.data = C[0].new("pmBatchedData *")
        self.data.fields = fields.value
        self.data.floatArray = self.buffer._float_arr
        self.data.intArray = self.buffer._int_arr

    def rewind(self) -> object:
        """Put the cursor at the first record and return the array struct."""
        arr = self.buffer._float_arr
        arr.num = 0
        return arr

    def check(self) -> None:
        """Refuse to go on if pymunk moved the array away from the numpy records."""
        if self.buffer._float_arr.arr != self._arr:
            raise RuntimeError("pymunk's batch getter outgrew its record array")


class _World:
    """One env's space and what its reset needs to put the space back as its build left it."""

    def __init__(self, space: pymunk.Space, bodies: list[pymunk.Body]) -> None:
        lib = C[1]
        self.space, self.bodies = space, bodies
        self._ptr = space._space
        self.shapes = list(space.shapes)  # build order
        self._ids = [int(lib.cpShapeGetHashID(s._shape)) for s in self.shapes]
        if self._ids != sorted(self._ids):
            raise RuntimeError("pymunk listed the shapes of a space out of their build order")
        self._counter = int(lib.cpSpaceGetShapeIDCounter(self._ptr))
        self._static = [s.body.body_type == pymunk.Body.STATIC for s in self.shapes]
        # Static geometry is never changed by a task (passage varies its wall by select_static),
        # so only the dynamic shapes' geometry is restored.
        self._geometry = [None if static else _geometry(s) for s, static in zip(self.shapes, self._static)]
        self._segments = [k for k, s in enumerate(self.shapes) if isinstance(s, pymunk.Segment) and not self._static[k]]
        self._circles = [k for k, s in enumerate(self.shapes) if isinstance(s, pymunk.Circle) and not self._static[k]]
        polys = [s for s, static in zip(self.shapes, self._static) if isinstance(s, pymunk.Poly) and not static]
        if polys or len(self._segments) + len(self._circles) + self._static.count(True) != len(self.shapes):
            raise NotImplementedError("PhysicsBatch restores circles and segments on dynamic bodies only")
        self._poses = [(tuple(body.position), body.angle) for body in bodies]
        if any(body.velocity != (0, 0) or body.angular_velocity != 0 for body in bodies):
            raise ValueError("build() must leave its bodies at rest")
        self.constraints = list(space.constraints)
        if any(type(c) is not pymunk.PivotJoint for c in self.constraints):
            raise NotImplementedError("PhysicsBatch's reset renews PivotJoints only")
        self._bind()

    def __getstate__(self) -> dict[str, object]:
        return {k: v for k, v in self.__dict__.items() if k not in ("_ptr", "_body_ptrs", "_joints")}

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._bind()

    def _bind(self) -> None:
        """The C-side handles on the space, bodies and joints (rebuilt after unpickling)."""
        self._ptr = self.space._space
        self._body_ptrs = [body._body for body in self.bodies]
        self._joints = [
            (
                c.a._body,
                c.b._body,
                tuple(c.anchor_a),
                tuple(c.anchor_b),
                (c.max_force, c.max_bias, c.error_bias, c.collide_bodies),
            )
            for c in self.constraints
        ]

    def rebuild(self) -> None:
        """Remove every shape, restore the build state of bodies and shapes, add the shapes back."""
        lib, space, ptr = C[1], self.space, self._ptr
        # Direct C calls for the shapes pymunk lists as present, which stay so; pymunk's own
        # calls for those select_static removed, so that pymunk's lists stay right.
        listed = [s.space is space for s in self.shapes]
        for shape, present in zip(self.shapes, listed):
            if present:  # drops the shape's cached arbiters and its tree leaf and pairs
                lib.cpSpaceRemoveShape(ptr, shape._shape)
        for body, (position, angle) in zip(self._body_ptrs, self._poses):
            lib.cpBodyUpdatePosition(body, 0.0)  # moves nothing, clears the bias velocity
            lib.cpBodySetVelocity(body, (0.0, 0.0))
            lib.cpBodySetAngularVelocity(body, 0.0)
            lib.cpBodySetPosition(body, position)
            lib.cpBodySetAngle(body, angle)
        for k in self._segments + self._circles:  # only where a task changed it (see _geometry)
            shape, built = self.shapes[k], self._geometry[k]
            if _geometry(shape) != built:
                _restore(shape, built)
        for shape, hash_id, present in zip(self.shapes, self._ids, listed):
            lib.cpSpaceSetShapeIDCounter(ptr, hash_id)
            if present:
                lib.cpSpaceAddShape(ptr, shape._shape)
            else:
                space.add(shape)
        lib.cpSpaceSetShapeIDCounter(ptr, self._counter)
        for joint, (a, b, anchor_a, anchor_b, settings) in zip(self.constraints, self._joints):
            # Initialised in place, as pymunk.PivotJoint does a new one: the accumulated impulse is zero.
            lib.cpSpaceRemoveConstraint(ptr, joint._constraint)
            lib.cpPivotJointInit(C[0].cast("cpPivotJoint *", joint._constraint), a, b, anchor_a, anchor_b)
            max_force, max_bias, error_bias, collide = settings
            lib.cpConstraintSetMaxForce(joint._constraint, max_force)
            lib.cpConstraintSetMaxBias(joint._constraint, max_bias)
            lib.cpConstraintSetErrorBias(joint._constraint, error_bias)
            lib.cpConstraintSetCollideBodies(joint._constraint, collide)
            lib.cpSpaceAddConstraint(ptr, joint._constraint)
        lib.cpSpaceSetCurrentTimeStep(ptr, 0.0)  # a fresh space's: no cached impulse to scale

    def select_static(self, keep: NDArray[np.bool_]) -> None:
        statics = [s for s, static in zip(self.shapes, self._static) if static]
        if keep.shape != (len(statics),):
            raise ValueError(f"keep has {keep.size} flags for {len(statics)} static shapes")
        drop = [s for s, k in zip(statics, keep) if not k and s.space is self.space]
        if drop:
            self.space.remove(*drop)


def _geometry(shape: pymunk.Shape) -> tuple[object, ...]:
    """What a task may change of a dynamic shape between episodes, as pymunk's C getters return it."""
    lib = C[1]
    if isinstance(shape, pymunk.Segment):
        a, b = lib.cpSegmentShapeGetA(shape._shape), lib.cpSegmentShapeGetB(shape._shape)
        return ((a.x, a.y), (b.x, b.y), shape.radius)
    if isinstance(shape, pymunk.Circle):
        offset = lib.cpCircleShapeGetOffset(shape._shape)
        return (shape.radius, (offset.x, offset.y))
    return ()


def _restore(shape: pymunk.Shape, geometry: tuple[object, ...]) -> None:
    # pymunk's unsafe setters call the same C functions a task's change did. A segment's
    # normal comes out turned by pi (cpSegmentShapeSetEndpoints uses cpvperp where the
    # constructor uses cpvrperp), as it does after the task sets its endpoints again at
    # this reset, which balance and wheel do at every reset.
    if isinstance(shape, pymunk.Segment):
        a, b, radius = geometry
        shape.unsafe_set_endpoints(a, b)
        shape.unsafe_set_radius(radius)
    else:
        radius, offset = geometry
        shape.unsafe_set_radius(radius)
        shape.unsafe_set_offset(offset)
