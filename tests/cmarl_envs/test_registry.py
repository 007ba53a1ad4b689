"""Names and discovery: the registry, the Gymnasium ids, the module-qualified form."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import gymnasium
import pytest
from envtools import TASK_NAMES

import cmarl_envs
from cmarl_envs.core.registry import NATIVE_VECTOR_FAMILIES, PRESETS, TASKS, family, gym_id, task_module
from cmarl_envs.core.vector import BatchedJointVectorEnv
from cmarl_envs.wrappers import JointAgentEnv

PHYSICS_DIR = pathlib.Path(cmarl_envs.__file__).parent / "physics"


def test_every_physics_module_is_registered():
    modules = sorted(p.stem for p in PHYSICS_DIR.glob("*_v[0-9].py"))
    registered = sorted(TASKS[n].rsplit(".", 1)[1] for n in cmarl_envs.list_envs() if "physics" in TASKS[n])
    assert set(modules) <= set(registered)
    assert {"balance", "dispersion", "passage", "reverse_transport", "wheel"} <= set(cmarl_envs.list_envs())


def test_gym_ids():
    assert gym_id("reverse_transport") == "cmarl_envs/ReverseTransport-v0"
    for name in cmarl_envs.list_envs():
        assert gym_id(name) in gymnasium.registry


@pytest.mark.parametrize("name", TASK_NAMES)
def test_make_and_make_vec(name):
    mod = task_module(name)
    assert mod.parallel_env(**PRESETS.get(name, {})).metadata["name"] == f"{name}_v0"
    assert isinstance(gymnasium.make(gym_id(name)).unwrapped, JointAgentEnv)
    if family(name) not in NATIVE_VECTOR_FAMILIES:
        return
    vec = gymnasium.make_vec(gym_id(name), num_envs=2)
    assert isinstance(vec, BatchedJointVectorEnv) and vec.num_envs == 2


def test_module_qualified_ids_work_in_a_fresh_interpreter():
    code = (
        "import sys, gymnasium\n"
        "assert 'cmarl_envs' not in sys.modules\n"
        f"for name in {TASK_NAMES!r}:\n"
        "    camel = ''.join(p.capitalize() for p in name.split('_'))\n"
        "    env = gymnasium.make(f'cmarl_envs:cmarl_envs/{camel}-v0')\n"
        "    obs, info = env.reset(seed=0)\n"
        "    env.step(env.action_space.sample(mask=tuple(obs['action_mask'])))\n"
        "print('ok')\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd="/", timeout=120)
    assert out.returncode == 0, out.stderr
    # nothing of ours on stdout; libsumo itself prints a notice when the installed pyarrow (e.g. Ray's) is
    # not the libarrow it was built against
    lines = [ln for ln in out.stdout.splitlines() if not ln.startswith(LIBSUMO_PYARROW_NOTICE)]
    assert lines == ["ok"], out.stdout


LIBSUMO_PYARROW_NOTICE = ("Warning! pyarrow is installed with version", " Try to uninstall pyarrow")


def test_docs_list_every_physics_context_feature():
    docs = (pathlib.Path(__file__).parents[2] / "docs" / "physics.md").read_text()
    for name in cmarl_envs.list_envs():
        if "physics" not in TASKS[name]:
            continue
        start = docs.index(f"(`{name}`, `{gym_id(name)}`)")
        end = docs.find("\n## ", start)
        section = docs[start : end if end > 0 else None]
        for f in cmarl_envs.make(name).get_context_features():
            assert f"| {f.name}" in section or f"| `{f.name}`" in section, (
                f"docs/physics.md: {name} does not document {f.name}"
            )


def test_list_envs_by_family():
    assert cmarl_envs.list_envs("physics") == ["balance", "dispersion", "passage", "reverse_transport", "wheel"]
    assert all(cmarl_envs.is_available(n) for n in cmarl_envs.list_envs("physics"))
    with pytest.raises(ValueError, match="unknown family 'chess'"):
        cmarl_envs.list_envs("chess")
    with pytest.raises(ValueError, match="unknown task"):
        cmarl_envs.is_available("chess")
