"""The clients a researcher plugs in, on every physics task that imports.

* PettingZoo's SuperSuit + SB3 PPO recipe (``examples/sb3_ppo_supersuit.py``) builds,
  learns for a few hundred agent-steps and predicts valid actions;
* Gymnasium's own ``SyncVectorEnv`` and ``AsyncVectorEnv`` over ``gymnasium.make`` thunks
  give, for the same seeds and actions, what the native ``make_vec`` env gives (both
  autoreset with ``NEXT_STEP``; ``reset(seed=s)`` seeds env ``i`` with ``s + i``);
* ``examples/render_gif.py`` writes a multi-frame GIF.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import gymnasium
import numpy as np
import pytest

import cmarl_envs
from cmarl_envs.core.registry import gym_id

ROOT = Path(__file__).resolve().parents[2]
PHYSICS = cmarl_envs.list_envs("physics")


def require_task(name: str) -> None:
    """Skip unless the task can be built here."""
    if not cmarl_envs.is_available(name):
        pytest.skip(f"{name}: its simulator does not import here")


def load_example(stem: str) -> ModuleType:
    """Import ``examples/<stem>.py`` (``examples/`` is not a package)."""
    name = f"cmarl_example_{stem}"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{stem}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # so pickle finds its functions by reference
        spec.loader.exec_module(module)
    return sys.modules[name]


# --------------------------------------------------------------------------- SuperSuit + SB3
@pytest.mark.parametrize("continuous", [False, True], ids=["discrete", "continuous"])
@pytest.mark.parametrize("name", PHYSICS)
def test_supersuit_sb3_ppo_learns_and_predicts(name, continuous):
    pytest.importorskip("supersuit")
    pytest.importorskip("stable_baselines3")
    require_task(name)
    example = load_example("sb3_ppo_supersuit")
    n_agents = len(cmarl_envs.make(name).possible_agents)
    venv = example.make_vec_env(name, 2, seed=0, max_cycles=10, continuous_actions=continuous)
    assert venv.num_envs == 2 * n_agents  # one SB3 slot per agent

    model = example.build_model(venv, seed=0, n_steps=32, batch_size=64, n_epochs=1)
    model.learn(256)
    assert model.num_timesteps >= 256
    assert model.ep_info_buffer, "VecMonitor logged no episode (max_cycles=10, so some must end)"
    assert all(np.isfinite(ep["r"]) for ep in model.ep_info_buffer)

    obs = venv.reset()
    assert obs.shape == (venv.num_envs, *venv.observation_space.shape)
    actions, _ = model.predict(obs, deterministic=True)
    assert len(actions) == venv.num_envs
    assert all(venv.action_space.contains(np.asarray(a, dtype=venv.action_space.dtype)) for a in actions)
    venv.close()


def test_supersuit_copies_are_seeded_apart_and_reproducibly():
    pytest.importorskip("supersuit")
    pytest.importorskip("stable_baselines3")
    name = "balance"
    require_task(name)
    example = load_example("sb3_ppo_supersuit")

    def first_contexts(seed):
        venv = example.make_vec_env(name, 3, seed=seed)
        copies = venv.venv.venv.vec_envs  # VecMonitor -> SB3 wrapper -> ConcatVecEnv
        contexts = [copy.par_env.context for copy in copies]
        venv.close()
        return contexts

    contexts = first_contexts(5)
    assert contexts == first_contexts(5)
    assert contexts[0] != contexts[1] != contexts[2]


@pytest.mark.parametrize("name", PHYSICS)
def test_env_survives_supersuit_copy(name):
    """``concat_vec_envs_v1`` makes its copies by a cloudpickle round trip of one env."""
    cloudpickle = pytest.importorskip("cloudpickle")
    require_task(name)
    env = cmarl_envs.make(name, max_cycles=15)
    env.reset(seed=1)
    copy = cloudpickle.loads(cloudpickle.dumps(env))
    actions = np.random.default_rng(0).integers(0, env.action_space(env.possible_agents[0]).n, size=(20, env.n_agents))
    observed = []
    for e in (env, copy):
        obs, _ = e.reset(seed=3)
        trace = [np.stack([obs[a] for a in e.possible_agents])]
        for a in actions:
            if not e.agents:
                break
            obs, _, _, _, _ = e.step({agent: int(a[i]) for i, agent in enumerate(e.possible_agents)})
            trace.append(np.stack([obs[agent] for agent in e.possible_agents]))
        observed.append(np.stack(trace))
    np.testing.assert_array_equal(observed[0], observed[1])


# --------------------------------------------------------------------------- Gymnasium vector envs
def _assert_same_step(native, other, t):
    for key in native[0]:
        np.testing.assert_allclose(native[0][key], other[0][key], rtol=1e-6, atol=1e-7, err_msg=f"obs[{key!r}], t={t}")
    np.testing.assert_allclose(native[1], other[1], rtol=1e-6, atol=1e-9, err_msg=f"reward, t={t}")
    np.testing.assert_array_equal(native[2], other[2], err_msg=f"terminated, t={t}")
    np.testing.assert_array_equal(native[3], other[3], err_msg=f"truncated, t={t}")


@pytest.mark.parametrize("vector_class", ["sync", "async"])
@pytest.mark.parametrize("name", PHYSICS)
def test_gymnasium_vector_envs_match_native(name, vector_class):
    require_task(name)
    num_envs, steps, seed = 3, 30, 11
    kwargs = {"max_cycles": 12}  # two autoresets inside the rollout
    native = gymnasium.make_vec(gym_id(name), num_envs=num_envs, **kwargs)
    thunks = [lambda: gymnasium.make(gym_id(name), **kwargs) for _ in range(num_envs)]
    cls = gymnasium.vector.SyncVectorEnv if vector_class == "sync" else gymnasium.vector.AsyncVectorEnv
    other = cls(thunks)
    try:
        assert native.metadata["autoreset_mode"] == other.metadata["autoreset_mode"]
        assert native.single_observation_space == other.single_observation_space
        assert native.single_action_space == other.single_action_space
        obs_native, _ = native.reset(seed=seed)
        obs_other, _ = other.reset(seed=seed)
        zeros = (np.zeros(num_envs), np.zeros(num_envs, bool), np.zeros(num_envs, bool))
        _assert_same_step((obs_native, *zeros), (obs_other, *zeros), -1)
        nvec = native.single_action_space.nvec
        actions = np.random.default_rng(seed).integers(0, nvec, size=(steps, num_envs, len(nvec)))
        ends = 0
        for t, a in enumerate(actions):
            out_native, out_other = native.step(a), other.step(a)
            _assert_same_step(out_native, out_other, t)
            ends += int(np.sum(out_native[2] | out_native[3]))
        assert ends >= num_envs  # the comparison crossed at least one autoreset per env
    finally:
        native.close()
        other.close()


# --------------------------------------------------------------------------- GIF example
def test_render_gif_example_writes_an_animation(tmp_path, capsys):
    image = pytest.importorskip("PIL.Image")
    name = "balance"
    require_task(name)
    example = load_example("render_gif")
    out = tmp_path / "gifs" / "{task}.gif"
    assert example.main(["--task", name, "--max-cycles", "5", "--seed", "0", "--out", str(out)]) == 0
    path = tmp_path / "gifs" / f"{name}.gif"
    with image.open(path) as gif:
        assert gif.format == "GIF"
        assert gif.n_frames >= 2
        assert gif.info.get("loop") == 0
        size = gif.size
    frame = cmarl_envs.make(name, render_mode="rgb_array")
    frame.reset(seed=0)
    assert size == frame.render().shape[1::-1]
    assert f"{name}: return" in capsys.readouterr().out


def test_render_gif_all_needs_a_task_placeholder():
    example = load_example("render_gif")
    with pytest.raises(SystemExit):
        example.parse_args(["--all", "--out", "one.gif"])
