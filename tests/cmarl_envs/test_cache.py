"""The cache folder (``CMARL_CACHE``, ``XDG_CACHE_HOME``), numba's cache under it, the one-time
compile notice, and the modes of the traffic files written there."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from cmarl_envs.core import cache

ROOT = Path(__file__).resolve().parents[2]


def _env(**extra: str) -> dict[str, str]:
    """This process's environment without the cache variables, plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if k not in ("CMARL_CACHE", "XDG_CACHE_HOME", "NUMBA_CACHE_DIR")}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return {**env, **extra}


def _python(code: str, env: dict[str, str], cwd: Path) -> str:
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], env=env, cwd=cwd, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_cache_dir_prefers_cmarl_cache_then_xdg_then_home(tmp_path, monkeypatch):
    monkeypatch.delenv("CMARL_CACHE", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.cache_dir() == tmp_path / "home" / ".cache" / "cmarl"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")  # the XDG spec: relative paths are invalid
    assert cache.cache_dir("traffic") == tmp_path / "home" / ".cache" / "cmarl" / "traffic"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_dir("traffic") == tmp_path / "xdg" / "cmarl" / "traffic"
    monkeypatch.setenv("CMARL_CACHE", str(tmp_path / "shared"))
    assert cache.cache_dir("numba") == tmp_path / "shared" / "numba"


def test_importing_cmarl_envs_sets_numba_cache_dir_only_when_unset(tmp_path):
    code = "import os, cmarl_envs; print(os.environ['NUMBA_CACHE_DIR'])"
    assert _python(code, _env(XDG_CACHE_HOME=str(tmp_path)), tmp_path) == str(tmp_path / "cmarl" / "numba")
    assert _python(code, _env(CMARL_CACHE=str(tmp_path / "c")), tmp_path) == str(tmp_path / "c" / "numba")
    mine = str(tmp_path / "mine")
    assert _python(code, _env(XDG_CACHE_HOME=str(tmp_path), NUMBA_CACHE_DIR=mine), tmp_path) == mine
    # numba imported first: its configuration is reloaded, so the folder still holds
    code = "import numba, cmarl_envs; from numba.core import config; print(config.CACHE_DIR)"
    assert _python(code, _env(XDG_CACHE_HOME=str(tmp_path)), tmp_path) == str(tmp_path / "cmarl" / "numba")


def test_numba_cache_lands_under_xdg_cache_home_with_one_notice(tmp_path):
    """A tiny ``njit(cache=True)`` module under the mechanism the skirmish and attention kernels use."""
    tiny = "from numba import njit\n\n\n@njit(cache=True)\ndef add(a, b):\n    return a + b\n"
    (tmp_path / "tinyjit.py").write_text(tiny)
    code = """
        import warnings
        import cmarl_envs
        from cmarl_envs.core.cache import CompilationNotice, notify_first_compile

        notify_first_compile("tinyjit", "the tiny kernel", "a second")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            import tinyjit

            assert tinyjit.add(1, 2) == 3 and tinyjit.add(1.5, 2.0) == 3.5
        notices = [w for w in caught if issubclass(w.category, CompilationNotice)]
        print(len(notices), notices[0].message if notices else "")
    """
    env = _env(XDG_CACHE_HOME=str(tmp_path / "xdg"), PYTHONPATH=f"{ROOT}{os.pathsep}{tmp_path}")
    count, _, message = _python(code, env, tmp_path).partition(" ")
    assert count == "1", "two signatures compiled, one notice"
    assert "the tiny kernel" in message and str(tmp_path / "xdg" / "cmarl" / "numba") in message
    written = list((tmp_path / "xdg" / "cmarl" / "numba").rglob("tinyjit.add-*"))
    assert any(p.suffix == ".nbi" for p in written) and any(p.suffix == ".nbc" for p in written)
    assert not list(tmp_path.glob("__pycache__/*.nb*")), "nothing beside the sources"
    assert _python(code, env, tmp_path) == "0", "the second process loads the cache: no notice"


@pytest.mark.parametrize("umask", [0o022, 0o002])
def test_write_text_atomic_uses_the_umask_mode(tmp_path, umask):
    old = os.umask(umask)
    try:
        target = tmp_path / "a" / "b.txt"
        cache.write_text_atomic(target, "x\n", suffix=".txt")
    finally:
        os.umask(old)
    assert target.read_text() == "x\n"
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask
    assert stat.S_IMODE(target.parent.stat().st_mode) == 0o777 & ~umask
    assert [p.name for p in target.parent.iterdir()] == ["b.txt"], "no temporary file left"


@pytest.mark.sumo
@pytest.mark.parametrize("umask", [0o022, 0o002])
def test_traffic_cache_is_group_readable_under_xdg_cache_home(tmp_path, monkeypatch, umask):
    pytest.importorskip("libsumo")
    import cmarl_envs
    from cmarl_envs.traffic.networks import demo_scenario

    monkeypatch.delenv("CMARL_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    old = os.umask(umask)
    try:
        cmarl_envs.make("traffic_grid3x4").close()  # the net (netgenerate) and the route file
        demo_scenario()  # traffic_net's flows
    finally:
        os.umask(old)
    folder = tmp_path / "cmarl" / "traffic"
    files = sorted(p.name for p in folder.iterdir())
    assert any(f.endswith(".net.xml") for f in files) and any(f.endswith(".rou.xml") for f in files), files
    assert stat.S_IMODE(folder.stat().st_mode) == 0o777 & ~umask
    for p in folder.iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask, p.name
