"""Where cmarl keeps what it builds once and reuses: one cache folder for every family.

The folder is ``$CMARL_CACHE`` when that is set, else ``$XDG_CACHE_HOME/cmarl``, else
``~/.cache/cmarl``. Below it:

- ``traffic/``: the SUMO networks and route files that ``netgenerate`` and the traffic tasks
  write on first use (:mod:`cmarl_envs.traffic.networks`);
- ``numba/``: numba's compiled cache of the skirmish kernels and of CAID's attention kernel.
  Importing :mod:`cmarl_envs` sets ``NUMBA_CACHE_DIR`` to this folder unless you have set it
  yourself, so the compiled code lands in your cache instead of beside the sources in
  site-packages (which may be read-only or shared). Our kernels are filed under ``numba/by-content/``
  by their source's SHA-256 (:func:`key_numba_cache_by_content`), so copies of the same source share them.

Files are written with the ordinary mode that your umask gives (``0644`` or ``0664``), not the
``0600`` of :func:`tempfile.mkstemp`, so a cache shared through ``CMARL_CACHE`` is readable by the
group.

The first compilation of the numba kernels in a process, when no cache exists yet (or the
sources changed), is announced once with a :class:`CompilationNotice` warning. It is a warning
rather than a log record because Python shows it with no logging set up, once per place, and
it can be silenced by its class::

    warnings.filterwarnings("ignore", category=cmarl_envs.core.cache.CompilationNotice)
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any

__all__ = [
    "CompilationNotice",
    "cache_dir",
    "configure_numba_cache",
    "key_numba_cache_by_content",
    "notify_first_compile",
    "share_mode",
    "write_text_atomic",
]


class CompilationNotice(UserWarning):
    """A one-time notice that numba is compiling a family's kernels (no cache yet)."""


def cache_dir(*parts: str) -> Path:
    """The cmarl cache folder (see the module docstring), or a sub-folder of it; not created.

    :param parts: sub-folder names, e.g. ``cache_dir("traffic")``.
    :return: ``$CMARL_CACHE``, else ``$XDG_CACHE_HOME/cmarl``, else ``~/.cache/cmarl``, joined with ``parts``.
    """
    root = os.environ.get("CMARL_CACHE")
    if root:
        base = Path(root).expanduser()
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        # the XDG spec: a relative path is invalid and is ignored
        base = (Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".cache") / "cmarl"
    return base.joinpath(*parts)


def configure_numba_cache() -> None:
    """Point numba's on-disk cache at ``cache_dir("numba")``, unless ``NUMBA_CACHE_DIR`` is set already.

    Must run before numba creates the first ``cache=True`` function; :mod:`cmarl_envs` calls it on
    import. Where numba was imported earlier, its configuration is reloaded so the new folder holds.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    os.environ["NUMBA_CACHE_DIR"] = str(cache_dir("numba"))
    if "numba" in sys.modules:
        from numba.core import config

        config.reload_config()


#: packages whose numba functions are cached by the content of their source file (key_numba_cache_by_content)
_CONTENT_KEYED_PACKAGES = ("cmarl_envs", "caid_algo")


def _content_keyed(py_file: str) -> bool:
    return any(part in _CONTENT_KEYED_PACKAGES for part in Path(py_file).resolve().parent.parts)


def key_numba_cache_by_content() -> None:
    """Key numba's cache of our kernels by their source file's content, not its path and time.

    numba files a ``cache=True`` function under a folder named for its source file's absolute path
    and checks the file's modification time, so every copy of the same source (a second clone, a
    reinstalled wheel, the study's ``--snapshot`` runs) compiled the kernels again, 15-30 s each. The
    locator registered here (first in numba's list, for files of :data:`_CONTENT_KEYED_PACKAGES` only)
    files them under ``<NUMBA_CACHE_DIR>/by-content/<file>-<sha256 of its bytes>`` and stamps them with
    that digest, so identical sources share one entry and an edited file gets a new one. The modules
    with ``cache=True`` kernels call this before defining them. Where numba's cache internals differ
    (it is not public API), numba's own locators are left alone.
    """
    try:
        from numba.core import caching, config
    except ImportError:  # pragma: no cover - numba is a dependency
        return
    impl = getattr(caching, "CacheImpl", None)
    base = getattr(caching, "UserProvidedCacheLocator", None)
    if impl is None or base is None or not isinstance(getattr(impl, "_locator_classes", None), list):
        return
    if any(getattr(cls, "_cmarl_content_keyed", False) for cls in impl._locator_classes):
        return

    class ContentKeyedLocator(base):  # type: ignore[misc, valid-type]
        _cmarl_content_keyed = True

        def __init__(self, py_func: Any, py_file: str) -> None:
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            with open(py_file, "rb") as f:
                self._digest = hashlib.sha256(f.read()).hexdigest()
            name = f"{Path(py_file).stem}-{self._digest[:16]}"
            self._cache_path = os.path.join(config.CACHE_DIR, "by-content", name)

        def get_source_stamp(self) -> str:
            return self._digest

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            if not _content_keyed(py_file):
                return None
            return super().from_function(py_func, py_file)

    impl._locator_classes.insert(0, ContentKeyedLocator)


def _umask() -> int:
    """The process's umask, read without changing it where Linux reports it."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)  # elsewhere: the usual set-and-restore
    os.umask(mask)
    return mask


def share_mode(path: str | os.PathLike[str]) -> None:
    """Give a file made by :func:`tempfile.mkstemp` (mode ``0600``) the mode a plain ``open`` gives."""
    os.chmod(path, 0o666 & ~_umask())


def write_text_atomic(path: Path, text: str, suffix: str = "") -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename, with the umask's mode.

    Concurrent first uses never see half a file; the parent folder is created as needed.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=suffix, dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        share_mode(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _first_frame_outside(*prefixes: str) -> int:
    """The ``stacklevel`` of the first caller of ``on_start`` whose file starts with none of ``prefixes``."""
    frame, level = sys._getframe(2), 2  # 0: this function, 1: on_start, 2: numba's event code
    while frame is not None and frame.f_code.co_filename.startswith(prefixes):
        frame, level = frame.f_back, level + 1
    return level


def notify_first_compile(module: str, what: str, seconds: str) -> None:
    """Warn once (a :class:`CompilationNotice`) when numba first compiles a function of ``module``.

    numba fires its ``numba:compile`` event only when it compiles, never when it loads a function
    from its cache, so the notice appears exactly when a process pays the compile time.

    :param module: the ``__name__`` of the module whose ``njit`` functions are watched.
    :param what: what is compiled, for the message (``"the skirmish kernels"``).
    :param seconds: how long it takes, for the message (``"about 15-30 s"``).
    """
    import numba
    from numba.core import event

    class FirstCompile(event.Listener):
        done = False

        def on_start(self, ev: Any) -> None:
            dispatcher = (ev.data or {}).get("dispatcher")
            if self.done or getattr(getattr(dispatcher, "py_func", None), "__module__", None) != module:
                return
            self.done = True
            where = os.environ.get("NUMBA_CACHE_DIR") or "numba's default cache folder"
            warnings.warn(
                f"cmarl: numba is compiling {what} (nothing in its cache for these argument types yet), "
                f"which takes {seconds}; later processes load the compiled code from {where}",
                CompilationNotice,
                stacklevel=_first_frame_outside(os.path.dirname(numba.__file__), contextlib.__file__),
            )

        def on_end(self, ev: Any) -> None:
            pass

    event.register("numba:compile", FirstCompile())
