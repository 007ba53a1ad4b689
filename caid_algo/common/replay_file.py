"""The replay-buffer file (format 1): an ``.npz``-style zip of plain arrays, read without pickle.

Members: ``meta.npy``, a 0-d string array holding JSON (``format``
``"caid_algo.replay_buffer"``, ``format_version`` 1, ``capacity``, ``pos``, ``n_episodes``,
``dims``, ``rng``: the sampling generator's state), and per stored episode ``i`` (in ring order)
``ep<i>.<field>.npy`` for each field of :class:`~caid_algo.common.buffer.Episode`. One member
per episode array keeps ``save`` from copying the whole buffer into one array first.
``numpy.load(path, allow_pickle=False)`` reads it too. :class:`ReplayBufferFiles` gives a model
``save_replay_buffer`` (written atomically) and ``load_replay_buffer``.
"""

from __future__ import annotations

import json
from typing import IO, Any

import numpy as np

from caid_algo.common.buffer import Episode, EpisodeReplayBuffer
from caid_algo.common.checks import check_path
from caid_algo.common.files import ModelFileError, ZipReader, atomic_write, npy_bytes, read_json, read_npy, write_member
from caid_algo.common.rng_state import RNGStateError, bit_generator, to_json
from caid_algo.common.runner import JointDims

FORMAT = "caid_algo.replay_buffer"
FORMAT_VERSION = 1
#: the most ``meta.npy`` (JSON of a few counters and one generator state) may hold
META_LIMIT = 2**20
WHAT = f"a caid_algo replay buffer ({FORMAT} format {FORMAT_VERSION}, written by save_replay_buffer())"
#: the dtype of each episode field, and its shape from (length L, dims)
_FIELDS: dict[str, tuple[np.dtype[Any], Any]] = {
    "obs": (np.dtype(np.float32), lambda L, d: (L + 1, d.n_agents, d.obs_dim)),
    "state": (np.dtype(np.float32), lambda L, d: (L + 1, d.state_dim)),
    "action_mask": (np.dtype(np.int8), lambda L, d: (L + 1, d.n_agents, d.n_actions)),
    "actions": (np.dtype(np.int64), lambda L, d: (L, d.n_agents)),
    "rewards": (np.dtype(np.float32), lambda L, d: (L,)),
    "terminated": (np.dtype(np.bool_), lambda L, d: (L,)),
}


class ReplayBufferFiles:
    """``save_replay_buffer`` and ``load_replay_buffer`` for a model that keeps ``replay_buffer`` and ``dims``."""

    replay_buffer: EpisodeReplayBuffer
    dims: JointDims

    def save_replay_buffer(self, path: str) -> None:
        """Write the replay buffer's episodes, ring position and sampling generator as plain arrays, atomically.

        The format: :mod:`caid_algo.common.replay_file` (``numpy.load(path, allow_pickle=False)`` reads it).
        """
        path = check_path("path", path)
        atomic_write(path, lambda f: write_buffer(f, self.replay_buffer, self.dims))

    def load_replay_buffer(self, path: str) -> None:
        """Restore what :meth:`save_replay_buffer` wrote; a file that fails any check leaves the buffer as it was.

        :raises FileNotFoundError: if there is no file.
        :raises caid_algo.common.files.ModelFileError: if it is damaged, of another format, or does not fit
            this model (spaces, ``buffer_size``).
        """
        read_buffer(check_path("path", path), self.replay_buffer, self.dims)


def write_buffer(f: IO[bytes], buffer: EpisodeReplayBuffer, dims: JointDims) -> None:
    """Write ``buffer`` to the open file ``f``, one stored member at a time."""
    import zipfile

    meta = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "capacity": buffer.capacity, "pos": buffer.pos,
        "n_episodes": len(buffer), "dims": dims.__dict__, "rng": to_json(buffer.rng.bit_generator.state),
    }  # fmt: skip
    with zipfile.ZipFile(f, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
        write_member(zf, "meta.npy", npy_bytes(np.array(json.dumps(meta))))
        for i, episode in enumerate(buffer.episodes):
            for field, array in zip(Episode._fields, episode):
                write_member(zf, f"ep{i}.{field}.npy", npy_bytes(array))


def _check_meta(path: str, meta: Any, buffer: EpisodeReplayBuffer, dims: JointDims) -> dict[str, Any]:
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ModelFileError(f"{path}: meta.npy does not describe a caid_algo replay buffer; expected {WHAT}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(f"{path}: format_version {meta.get('format_version')!r}, expected {FORMAT_VERSION}")
    if meta.get("dims") != dims.__dict__:
        raise ModelFileError(f"{path}: episodes of {meta.get('dims')}, but this model's spaces are {dims.__dict__}")
    if meta.get("capacity") != buffer.capacity:
        raise ModelFileError(
            f"{path}: a buffer of capacity {meta.get('capacity')!r}, but this model's buffer_size is "
            f"{buffer.capacity}; build the model with buffer_size={meta.get('capacity')!r}"
        )
    n, pos = meta.get("n_episodes"), meta.get("pos")
    if type(n) is not int or not 0 <= n <= buffer.capacity or type(pos) is not int or not 0 <= pos < buffer.capacity:
        raise ModelFileError(f"{path}: n_episodes {n!r} and pos {pos!r} must be integers in [0, {buffer.capacity}]")
    if n < buffer.capacity and pos != n % buffer.capacity:
        raise ModelFileError(f"{path}: pos {pos} of a buffer that is not full must equal n_episodes {n}")
    return meta


def _check_episode(path: str, i: int, arrays: dict[str, np.ndarray], dims: JointDims) -> Episode:
    length = arrays["rewards"].shape[0] if arrays["rewards"].ndim == 1 else -1
    for field, (dtype, shape) in _FIELDS.items():
        a = arrays[field]
        if a.dtype != dtype or length < 1 or a.shape != shape(length, dims):
            raise ModelFileError(
                f"{path}: ep{i}.{field} is {a.dtype} {a.shape}, expected {dtype} {shape(max(length, 1), dims)} "
                "(L >= 1 steps)"
            )
    for field in ("obs", "state", "rewards"):
        if not np.isfinite(arrays[field]).all():
            raise ModelFileError(f"{path}: ep{i}.{field} holds NaN or infinite values")
    if ((arrays["action_mask"] != 0) & (arrays["action_mask"] != 1)).any():
        raise ModelFileError(f"{path}: ep{i}.action_mask holds values other than 0 and 1")
    actions = arrays["actions"]
    if ((actions < 0) | (actions >= dims.n_actions)).any():
        raise ModelFileError(f"{path}: ep{i}.actions outside [0, {dims.n_actions})")
    return Episode(**arrays)


def read_buffer(path: str, buffer: EpisodeReplayBuffer, dims: JointDims) -> None:
    """Check the file entirely, then give ``buffer`` its episodes, ring position and generator state.

    :raises FileNotFoundError: if there is no file.
    :raises ModelFileError: if the file is damaged, of another format, or does not fit ``buffer`` and ``dims``;
        ``buffer`` is then left as it was.
    """
    with ZipReader(path, WHAT) as zf:
        if "meta.npy" not in zf.names:
            raise ModelFileError(f"{path}: no meta.npy member (a pickle written before format 1?); expected {WHAT}")
        meta_array = read_npy(path, "meta.npy", zf.read("meta.npy", META_LIMIT))
        if meta_array.dtype.kind != "U" or meta_array.ndim != 0:
            raise ModelFileError(f"{path}: meta.npy must be a 0-d string array")
        meta = _check_meta(path, read_json(path, "meta.npy", str(meta_array).encode()), buffer, dims)
        expected = {"meta.npy"} | {f"ep{i}.{f}.npy" for i in range(meta["n_episodes"]) for f in Episode._fields}
        if len(zf.names) != len(expected) or set(zf.names) != expected:
            extra, missing = sorted(set(zf.names) - expected)[:5], sorted(expected - set(zf.names))[:5]
            raise ModelFileError(f"{path}: members do not match n_episodes={meta['n_episodes']} (extra {extra}, "
                                 f"missing {missing})")  # fmt: skip
        try:
            rng = bit_generator(meta.get("rng"), f"{path}: meta rng")
        except RNGStateError as e:
            raise ModelFileError(str(e)) from None
        episodes = []  # read one member at a time: a large buffer is not held twice as bytes and arrays
        for i in range(meta["n_episodes"]):
            arrays = {f: read_npy(path, f"ep{i}.{f}.npy", zf.read(f"ep{i}.{f}.npy")) for f in Episode._fields}
            episodes.append(_check_episode(path, i, arrays, dims))
    buffer.episodes, buffer.pos = episodes, meta["pos"]
    buffer.rng = np.random.Generator(rng)
