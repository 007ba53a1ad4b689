"""Writing files so that an interrupted write loses nothing, and reading zips of data without trusting them.

:func:`atomic_write` writes beside the target, syncs, then renames over it: a ``KeyboardInterrupt``
(or a crash, or a full disk) at any point leaves either the previous file or the new one, never
a torn one. The readers turn every way a foreign or damaged file can fail (not a zip, a bad
CRC, a truncated member, bad JSON, an object array) into one :class:`ModelFileError` that names
the file, the member and what was expected; none of them unpickles anything, and none inflates
a member beyond its cap (:meth:`ZipReader.read`): a few compressed megabytes that claim, or
hold, gigabytes are refused before they reach memory.
"""

from __future__ import annotations

import io
import json
import os
import secrets
import zipfile
from collections.abc import Callable
from typing import IO, Any

import numpy as np

#: the most any member may inflate to, as a multiple of its compressed size (our files store members
#: uncompressed, ratio 1; deflate reaches about 1000 on a zip bomb), beyond :data:`INFLATION_FLOOR`
MAX_INFLATION = 32
#: what any member may inflate to whatever its compressed size (a small JSON member compresses well)
INFLATION_FLOOR = 2**20


class ModelFileError(ValueError):
    """A model or replay-buffer file that cannot be read: damaged, foreign, of another format or version."""


def atomic_write(path: str, write: Callable[[IO[bytes]], None]) -> None:
    """Call ``write(file)`` on a temporary file beside ``path``, fsync it, then rename it to ``path``.

    The rename (``os.replace``) is atomic on POSIX and Windows, so readers see the old file or
    the whole new one. On any exception, ``KeyboardInterrupt`` included, the temporary file is
    removed and ``path`` is left as it was.
    """
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, f".{os.path.basename(path)}.{secrets.token_hex(4)}.tmp")
    # os.open with 0o666 lets the umask decide the mode, as a plain open() of the target would
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:  # already renamed, or never written
            pass
        raise
    _sync_folder(folder)


def _sync_folder(folder: str) -> None:
    """Persist the rename itself (POSIX; Windows cannot open a folder and needs no such step)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class ZipReader:
    """The members of a zip, read one at a time and CRC-checked; every failure is a :class:`ModelFileError`.

    :param path: the file.
    :param what: what the file should be (for the errors), e.g. ``"a caid_algo model file"``.
    :raises FileNotFoundError: if there is no file.
    :raises ModelFileError: if it is not a readable zip.
    """

    def __init__(self, path: str, what: str) -> None:
        if not os.path.isfile(path):
            raise FileNotFoundError(f"{path}: no such file (expected {what})")
        self.path, self.what = path, what
        try:
            self._zf = zipfile.ZipFile(path)
            self.names = [info.filename for info in self._zf.infolist()]
        except Exception as e:  # zipfile, zlib and struct each have their own errors for a damaged file
            raise ModelFileError(f"{path}: not a readable zip ({type(e).__name__}: {e}); expected {what}") from None

    def read(self, name: str, limit: int | None = None) -> bytes:
        """The bytes of member ``name``, if it holds no more than its cap.

        The cap is ``limit`` (what the member can legitimately hold, e.g. a JSON header), and in any
        case :data:`MAX_INFLATION` times the member's compressed size (at least :data:`INFLATION_FLOOR`).
        The size the member declares is checked before anything is inflated, and the bytes actually
        inflated are counted too (a member that lies about its size stops at the cap).

        :param limit: the member's own cap in bytes (None: the inflation cap alone).
        :raises ModelFileError: for a member over its cap, or one that cannot be read.
        """
        try:
            info = self._zf.getinfo(name)
        except KeyError:
            raise ModelFileError(f"{self.path}: no member {name} (expected {self.what})") from None
        cap = max(INFLATION_FLOOR, MAX_INFLATION * info.compress_size)
        if limit is not None:
            cap = min(cap, limit)
        cap_text, hostile = f"its cap of {cap:,} bytes", f"(a damaged or hostile file; expected {self.what})"
        if info.file_size > cap:
            declared = f"declares {info.file_size:,} bytes, over {cap_text}"
            raise ModelFileError(f"{self.path}: member {name} {declared}: refused before inflating it {hostile}")
        try:
            with self._zf.open(info) as member:
                data = member.read(cap + 1)  # inflates at most cap + 1 bytes, whatever the header declared
        except Exception as e:  # a bad CRC, a truncated or undecodable member
            raise ModelFileError(f"{self.path}: member {name} cannot be read ({type(e).__name__}: {e})") from None
        if len(data) > cap:
            past = f"inflates past {cap_text} (it declares {info.file_size:,})"
            raise ModelFileError(f"{self.path}: member {name} {past}: refused {hostile}")
        return data

    def __enter__(self) -> ZipReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self._zf.close()


def write_zip(f: IO[bytes], members: dict[str, bytes]) -> None:
    """Write ``members`` as a stored (uncompressed) zip to the open file ``f``."""
    with zipfile.ZipFile(f, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, data in members.items():
            write_member(zf, name, data)


def write_member(zf: zipfile.ZipFile, name: str, data: bytes) -> None:
    """Add one stored member with a fixed timestamp, so that the same content gives the same bytes."""
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.external_attr = 0o644 << 16
    zf.writestr(info, data, zipfile.ZIP_STORED)


def read_json(path: str, member: str, data: bytes) -> Any:
    """Parse one member as JSON (UTF-8, no NaN or infinities).

    :raises ModelFileError: naming the file and member.
    """

    def no_constants(token: str) -> Any:
        raise ValueError(f"{token} is not a JSON number")

    try:
        return json.loads(data.decode("utf-8"), parse_constant=no_constants)
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise ModelFileError(f"{path}: {member} is not valid JSON ({type(e).__name__}: {e})") from None


def npy_bytes(array: np.ndarray) -> bytes:
    """One array in numpy's ``.npy`` format."""
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


def read_npy(path: str, member: str, data: bytes) -> np.ndarray:
    """Parse one ``.npy`` member: no object dtypes, and exactly as many bytes as its header declares.

    The size check comes before any allocation, so a header that declares a huge shape over a
    few bytes is an error, not a ``MemoryError``.

    :raises ModelFileError: naming the file and member.
    """
    fp = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(fp)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fp)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fp)
        else:
            raise ValueError(f"npy format version {version} (expected 1.0 or 2.0)")
        if dtype.hasobject:
            raise ValueError(f"dtype {dtype} holds Python objects")
        count = int(np.prod(shape, dtype=np.int64)) if shape else 1
        if count * dtype.itemsize != len(data) - fp.tell():
            raise ValueError(f"header declares {shape} {dtype}, but {len(data) - fp.tell()} data bytes follow")
        flat = np.frombuffer(data, dtype=dtype, count=count, offset=fp.tell())
        return flat.reshape(shape, order="F" if fortran else "C").copy()
    except Exception as e:  # numpy's header parser raises ValueError, SyntaxError, TypeError...
        raise ModelFileError(f"{path}: {member} is not a plain numeric .npy array ({type(e).__name__}: {e})") from None
