"""Issue 28: ``render_mode="human"`` shows the frames in a window where a display exists, refuses
clearly where none does, and PettingZoo's ``render_test`` passes either way."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from pettingzoo.test import render_test

import cmarl_envs
from cmarl_envs.core import window
from cmarl_envs.physics import balance_v0
from cmarl_envs.skirmish import skirmish_v0


class RecordingWindow(window.Window):
    """Stands in for the desktop window: keeps what it was shown."""

    opened: list[RecordingWindow] = []

    def __init__(self, title: str, fps: float) -> None:
        super().__init__(title, fps)
        self.frames: list[np.ndarray] = []
        self.closed = False
        RecordingWindow.opened.append(self)

    def show(self, frame):
        assert not self.closed
        self.frames.append(frame.copy())

    def close(self):
        self.closed = True


@pytest.fixture
def headless(monkeypatch):
    monkeypatch.setattr(window.sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


@pytest.fixture
def display(monkeypatch):
    """A display, and the window that our code would open there replaced by a recorder."""
    monkeypatch.setattr(window.sys, "platform", "linux")
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(window, "PygameWindow", RecordingWindow)
    monkeypatch.setattr(window, "MatplotlibWindow", RecordingWindow)
    monkeypatch.setattr(window, "_interactive_matplotlib", lambda: (True, "TkAgg"))
    RecordingWindow.opened = []
    return RecordingWindow.opened


def test_headless_human_mode_builds_and_refuses_at_reset(headless):
    env = cmarl_envs.make("balance", render_mode="human")
    assert env.metadata["render_modes"] == ["rgb_array"], "no display: 'human' is not offered"
    with pytest.raises(
        RuntimeError, match=r"render_mode='human' shows the frames in a window, and this process has no"
    ):
        env.reset(seed=0)
    with pytest.raises(RuntimeError, match="no display"):
        gym.make("cmarl_envs/Balance-v0", render_mode="human").reset(seed=0)


def skirmish_env(**kwargs):
    """render_test samples with the mask where the observation carries one."""
    return skirmish_v0.env(action_mask_in_obs=True, **kwargs)


@pytest.mark.parametrize("env_fn", [balance_v0.env, skirmish_env])
def test_render_test_passes_headless(headless, env_fn):
    render_test(env_fn)


def test_human_mode_shows_every_reset_and_step_and_render_returns_none(display):
    env = cmarl_envs.make("balance", render_mode="human")
    assert env.metadata["render_modes"] == ["rgb_array", "human"]
    env.reset(seed=0)
    (win,) = display
    assert win.title == "balance_v0" and win.fps == 10
    for _ in range(3):
        env.step({a: 0 for a in env.agents})
    assert env.render() is None
    assert len(win.frames) == 5, "one frame at reset, one per step, one for render()"
    assert all(f.shape == (400, 400, 3) and f.dtype == np.uint8 for f in win.frames)
    rgb = cmarl_envs.make("balance", render_mode="rgb_array")
    rgb.reset(seed=0)
    assert np.array_equal(win.frames[0], rgb.render()), "the window shows the rgb_array frame"
    env.close()
    assert win.closed


def test_render_test_passes_with_a_display_in_human_mode_too(display):
    render_test(skirmish_env)
    assert display and all(w.closed and w.frames for w in display), "render_test's human envs drew and closed"


def test_human_mode_without_a_window_toolkit_says_what_to_install(display, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_pygame(name, *args, **kwargs):
        if name == "pygame":
            raise ImportError("no pygame")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pygame)
    monkeypatch.setattr(window, "_interactive_matplotlib", lambda: (False, "agg"))
    env = cmarl_envs.make("balance", render_mode="human")
    with pytest.raises(
        RuntimeError, match=r"needs pygame \(pip install pygame\) or matplotlib .* backend here is 'agg'"
    ):
        env.reset(seed=0)


def test_the_vector_env_refuses_human_mode_and_unknown_modes():
    for mode in ("human", "bogus"):
        with pytest.raises(ValueError, match=f"render_mode='{mode}': expected None or 'rgb_array'"):
            cmarl_envs.core.registry.make_vector("balance", num_envs=2, render_mode=mode)


def test_matplotlibs_own_window_draws_frames(monkeypatch):
    """The real matplotlib window, on its non-interactive backend: it takes frames and closes."""
    plt = pytest.importorskip("matplotlib.pyplot")
    if window._interactive_matplotlib()[0]:
        pytest.skip("matplotlib would open a real window here")
    monkeypatch.setattr(plt, "pause", lambda seconds: None)
    win = window.MatplotlibWindow("balance_v0", 10)
    frame = np.zeros((40, 30, 3), np.uint8)
    win.show(frame)
    win.show(frame + 1)
    win.show(np.zeros((20, 20, 3), np.uint8))
    assert win._image.get_array().shape == (20, 20, 3)
    win.close()
    win.close()


def test_pygames_own_window_draws_frames(monkeypatch):
    """The real pygame window, on SDL's dummy video driver (skipped where pygame is not installed)."""
    pygame = pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    win = window.PygameWindow("balance_v0", 1000)
    win.show(np.zeros((40, 30, 3), np.uint8))
    assert pygame.display.get_surface().get_size() == (30, 40)
    win.show(np.full((20, 50, 3), 255, np.uint8))
    assert pygame.display.get_surface().get_size() == (50, 20)
    win.close()
    win.close()
    assert not pygame.display.get_init()
