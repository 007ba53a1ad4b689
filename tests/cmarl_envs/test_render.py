"""Frames of the physics family and the core's context caption; ``examples/render_gif.py --all`` and ``--model``."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest

Image = pytest.importorskip("PIL.Image")

import cmarl_envs  # noqa: E402
from cmarl_envs.physics import _draw  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
FRAME = (400, 400, 3)


def _pixel(frame: np.ndarray, canvas_xy: tuple[float, float], extent: float) -> tuple[int, ...]:
    """The pixel at a world point of a physics frame (400 px for ``2 * extent`` metres, y up)."""
    scale = FRAME[0] / (2 * extent)
    x, y = canvas_xy[0] * scale + FRAME[0] / 2, FRAME[0] / 2 - canvas_xy[1] * scale
    return tuple(int(c) for c in frame[int(round(y)), int(round(x))])


@pytest.mark.parametrize("name", cmarl_envs.list_envs("physics"))
def test_physics_frames_have_the_documented_shape(name):
    env = cmarl_envs.make(name, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == FRAME and frame.dtype == np.uint8


def test_goal_is_drawn_where_the_context_puts_it():
    env = cmarl_envs.make("balance", render_mode="rgb_array")
    for gx in (-0.8, 0.8):
        env.reset(seed=0, options={"context": {"goal_x": gx, "goal_y": 0.5}})
        assert _pixel(env.render(), (gx, 0.5), 1.3) == _draw.GOAL
        assert _pixel(env.render(), (-gx, 0.5), 1.3) == (255, 255, 255)


def test_agent_names_sit_beside_the_bodies_and_follow_the_permutation():
    env = cmarl_envs.make("balance", render_mode="rgb_array")
    frames, labels = [], []
    for seed in range(6):
        env.reset(seed=seed, options={"context": {"line_x": 0.0, "package_offset": 0.0}})
        labels.append(tuple(env.engine.entity_labels(0)))
        frame = env.render()
        frames.append(frame)
        for j in range(4):  # the body's centre keeps the agent colour: the name is not written on it
            assert _pixel(frame, env.task.world.pos[0, j], 1.3) == _draw.AGENT
    a, b = next((i, j) for i in range(6) for j in range(6) if labels[i] != labels[j])
    scale = FRAME[0] / 2.6
    x, y = env.task.world.pos[0, 0, 0] * scale + 200, 200 - env.task.world.pos[0, 0, 1] * scale
    window = (slice(int(y) - 22, int(y)), slice(int(x), int(x) + 16))  # above and right of body 0
    assert not np.array_equal(frames[a][window], frames[b][window]), "another name, other pixels"


def test_render_context_adds_a_caption_that_follows_the_context():
    env = cmarl_envs.make("balance", render_mode="rgb_array", render_context=True)
    env.reset(seed=0, options={"context": {"package_mass": 3.0}})
    light = env.render()
    env.reset(seed=0, options={"context": {"package_mass": 7.0}})
    heavy = env.render()
    assert light.shape[1] == FRAME[1] and light.shape[0] > FRAME[0] and light.shape == heavy.shape
    assert np.array_equal(light[: FRAME[0]], heavy[: FRAME[0]]), "the same scene"
    assert not np.array_equal(light[FRAME[0] :], heavy[FRAME[0] :]), "another caption"
    with pytest.raises(ValueError, match="render_context"):
        cmarl_envs.make("balance", render_context="yes")


def test_render_context_in_the_native_vector_env():
    vec = gymnasium.make_vec("cmarl_envs/Balance-v0", num_envs=2, render_mode="rgb_array", render_context=True)
    vec.reset(seed=0)
    frames = vec.render()
    assert len(frames) == 2 and frames[0].shape[0] > FRAME[0] and frames[0].dtype == np.uint8
    assert not np.array_equal(frames[0][FRAME[0] :], frames[1][FRAME[0] :]), "each env's own context"


def test_no_render_cost_without_render_mode():
    env = cmarl_envs.make("protoss_5_vs_5")
    env.reset(seed=0)
    env.step({a: 1 for a in env.agents})
    assert env.render() is None and env.task._drawer is None, "no drawer is ever built"


def _example():
    spec = importlib.util.spec_from_file_location("render_gif", ROOT / "examples" / "render_gif.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["render_gif"] = module
    spec.loader.exec_module(module)
    return module


def test_render_gif_all_writes_one_gif_per_family(tmp_path, capsys):
    example = _example()
    assert example.main(["--all", "--max-cycles", "3", "--out", str(tmp_path / "{task}.gif")]) == 0
    out = capsys.readouterr().out
    families = set()
    for task in example.ALL_TASKS:
        if not cmarl_envs.is_available(task):
            assert f"{task}: skipped" in out
            continue
        with Image.open(tmp_path / f"{task}.gif") as gif:
            assert gif.format == "GIF" and gif.n_frames >= 2
        families.add(cmarl_envs.core.registry.family(task))
    assert {"physics", "skirmish"} <= families
    assert families == {cmarl_envs.core.registry.family(t) for t in example.ALL_TASKS if cmarl_envs.is_available(t)}


def test_render_gif_rolls_out_a_saved_model_greedily(tmp_path, capsys):
    caid_algo = pytest.importorskip("caid_algo")
    model = caid_algo.CAID("cmarl_envs/Protoss5Vs5-v0", n_envs=1, seed=0)  # untrained: only the file matters
    model.save(str(tmp_path / "caid"))
    example = _example()
    out = tmp_path / "trained.gif"
    args = ["--task", "protoss_5_vs_5", "--model", str(tmp_path / "caid.zip"), "--max-cycles", "4", "--out", str(out)]
    assert example.main(args) == 0
    assert "greedy CAID" in capsys.readouterr().out
    with Image.open(out) as gif:
        assert gif.n_frames >= 2
    with pytest.raises(SystemExit):
        example.parse_args(["--all", "--model", "m.zip"])
