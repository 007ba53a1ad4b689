"""Array I/O and stepping of one pymunk space through pymunk's C batch iterators."""

from __future__ import annotations

import numpy as np
import pymunk
import pymunk.batch as pb
from numpy.typing import NDArray

try:  # pymunk's compiled module, for the direct calls of SpaceIO
    from pymunk._chipmunk import ffi as _ffi
    from pymunk._chipmunk import lib as _lib

    C: tuple[object, object] | None = (_ffi, _lib)
except ImportError:  # pragma: no cover - another pymunk layout: use the public API
    C = None

STATE = pb.BodyFields.ANGLE | pb.BodyFields.POSITION | pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
VEL = pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
POSE = pb.BodyFields.ANGLE | pb.BodyFields.POSITION
FORCE = pb.BodyFields.FORCE | pb.BodyFields.TORQUE


def record_ids(space: pymunk.Space) -> NDArray[np.int64]:
    """The body ids of ``space`` in the order pymunk's batch iterators walk them (dynamic bodies first)."""
    records = pb.Buffer()
    pb.get_space_bodies(space, pb.BodyFields.BODY_ID, records)
    return np.frombuffer(records.int_buf(), dtype=np.int64).copy()


def record_poses(space: pymunk.Space) -> NDArray[np.float64]:
    """``[R, 3]`` (angle, x, y) of every body of ``space``, in record order."""
    records = pb.Buffer()
    pb.get_space_bodies(space, POSE, records)
    return np.frombuffer(records.float_buf(), dtype=np.float64).reshape(-1, 3).copy()


class SpaceIO:
    """Array I/O and stepping of one space through pymunk's C batch iterators.

    pymunk's Python wrappers (``pymunk.batch.set_space_bodies``, ``Space.step``) build cffi
    structs and check callbacks on every call, several microseconds each; calling the same
    C functions with structs built once is about five times cheaper per call. Where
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
        self.fast = C is not None and hasattr(space, "_space") and hasattr(self._get, "_float_arr")
        self._view_ptr: object = None
        self._view: NDArray[np.float64] | None = None
        if self.fast:
            ffi, lib = C
            self._ptr = space._space
            self._setter = ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched")
            self._getter = ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")
            self._data = {
                key: _batched(ffi, self._buffers[key], fields)
                for key, fields in (("vel", VEL), ("force", FORCE), ("pose", POSE))
            }
            self._get_data = _batched(ffi, self._get, STATE)

    def _set(self, key: str, fields: pb.BodyFields) -> None:
        if self.fast:
            self._buffers[key]._float_arr.num = 0  # the setter reads from the start
            C[1].cpSpaceEachBody(self._ptr, self._setter, self._data[key])
        else:
            pb.set_space_bodies(self.space, fields, self._buffers[key])

    def set_velocity(self) -> None:
        """Write the velocity records."""
        self._set("vel", VEL)

    def set_force(self) -> None:
        """Write the force records (pymunk clears forces after each step)."""
        self._set("force", FORCE)

    def set_pose(self) -> None:
        """Write the pose records."""
        self._set("pose", POSE)

    def step(self, dt: float) -> None:
        """Advance the space by ``dt``."""
        if self.fast:
            C[1].cpSpaceStep(self._ptr, dt)
        else:
            self.space.step(dt)

    def read(self, out: NDArray[np.float64]) -> None:
        """Read (angle, x, y, vx, vy, angular velocity) of every body into ``out`` ``[R, 6]``."""
        out[:] = self.records(out.shape[0])

    def records(self, n_records: int) -> NDArray[np.float64]:
        """``[R, 6]`` (angle, x, y, vx, vy, angular velocity) of every body, a view valid until the next read."""
        if not self.fast:
            self._get.clear()
            pb.get_space_bodies(self.space, STATE, self._get)
            return np.frombuffer(self._get.float_buf(), dtype=np.float64).reshape(n_records, 6)
        records = self._get._float_arr
        records.num = 0
        C[1].cpSpaceEachBody(self._ptr, self._getter, self._get_data)
        if records.arr != self._view_ptr:  # pymunk grew its array: look at the new one
            self._view_ptr = records.arr
            buffer = C[0].buffer(records.arr, n_records * 6 * 8)
            self._view = np.frombuffer(buffer, dtype=np.float64).reshape(n_records, 6)
        assert self._view is not None
        return self._view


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
