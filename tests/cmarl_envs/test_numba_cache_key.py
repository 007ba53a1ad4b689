"""numba caches our kernels by their source's content: a copy elsewhere loads, an edit compiles (issue 29)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("numba")

ROOT = Path(__file__).resolve().parents[2]
KERNEL = """
from cmarl_envs.core.cache import key_numba_cache_by_content
key_numba_cache_by_content()
import numba

@numba.njit(cache=True)
def twice(x):
    return {factor} * x
"""
PROBE = """
import importlib.util, json, sys
from numba.core import event
compiled = []
class Listen(event.Listener):
    def on_start(self, ev):
        compiled.append(1)
    def on_end(self, ev):
        pass
event.register("numba:compile", Listen())
spec = importlib.util.spec_from_file_location("cmarl_probe_kernel", sys.argv[1])
module = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = module  # importable by name, as a package's module is
spec.loader.exec_module(module)
print(json.dumps({"value": module.twice(21), "compiled": len(compiled) > 0}))
"""


def _run(kernel: Path, cache: Path) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", PROBE, str(kernel)], capture_output=True, text=True, env=env,
                         timeout=300, check=True)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def _write(folder: Path, factor: int) -> Path:
    path = folder / "cmarl_envs" / "probe_kernel.py"  # under a folder named as our package: content-keyed
    path.parent.mkdir(parents=True)
    path.write_text(KERNEL.format(factor=factor))
    return path


def test_a_copy_of_the_same_source_loads_the_compiled_code(tmp_path):
    cache = tmp_path / "cache"
    first = _write(tmp_path / "checkout_a", 2)
    assert _run(first, cache) == {"value": 42, "compiled": True}
    copy = _write(tmp_path / "checkout_b", 2)  # another path, another modification time, the same bytes
    os.utime(copy, (1, 1))
    assert _run(copy, cache) == {"value": 42, "compiled": False}, "loaded from the cache, not compiled again"
    edited = _write(tmp_path / "checkout_c", 3)
    assert _run(edited, cache) == {"value": 63, "compiled": True}, "an edited source is compiled afresh"
    assert {p.name.rsplit("-", 1)[0] for p in (cache / "by-content").iterdir()} == {"probe_kernel"}
