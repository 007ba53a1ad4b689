"""``render_mode="human"``: the env's frames in a desktop window (pygame, or else matplotlib).

Gymnasium's and PettingZoo's convention: in ``"human"`` mode the env draws each frame
itself, at every ``reset`` and ``step``, and ``render()`` returns ``None``. The window opens
at the first ``reset``. pygame is used where it is installed (``pip install pygame``), else
matplotlib with an interactive backend (TkAgg, QtAgg, ...). Where the process has no display
(Linux without ``DISPLAY`` or ``WAYLAND_DISPLAY``: a server, a container, CI), ``reset`` in
``"human"`` mode raises ``RuntimeError`` saying so; building the env does not, because
PettingZoo's ``render_test`` builds every env with ``render_mode="human"`` only to read its
``metadata["render_modes"]``, which lists ``"human"`` only where a display exists.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import numpy as np
from numpy.typing import NDArray

NO_DISPLAY = (
    "render_mode='human' shows the frames in a window, and this process has no display (neither DISPLAY "
    "nor WAYLAND_DISPLAY is set): build the env with render_mode='rgb_array' and keep the frames "
    "(examples/render_gif.py writes them to a GIF), or run where a display is"
)
NO_TOOLKIT = (
    "render_mode='human' needs pygame (pip install pygame) or matplotlib with an interactive backend "
    "(TkAgg, QtAgg, ...) to open a window; matplotlib's backend here is {backend!r}"
)


def display_available() -> bool:
    """Whether this process can open a window: always on macOS and Windows; on Linux and other
    Unixes, where ``DISPLAY`` (X11) or ``WAYLAND_DISPLAY`` is set."""
    if sys.platform == "darwin" or sys.platform.startswith("win"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def render_modes(modes: list[str]) -> list[str]:
    """``modes`` and ``"human"`` where a display exists (an env's ``metadata["render_modes"]``)."""
    return [*modes, "human"] if display_available() and "human" not in modes else list(modes)


class Window:
    """A window that shows ``HxWx3`` uint8 frames, at most ``fps`` of them a second."""

    def __init__(self, title: str, fps: float) -> None:
        self.title, self.fps = title, float(fps)

    def show(self, frame: NDArray[np.uint8]) -> None:
        """Draw ``frame``, then wait out the rest of its ``1 / fps`` seconds."""
        raise NotImplementedError

    def close(self) -> None:
        """Close the window (closing twice is fine)."""


class PygameWindow(Window):
    """The window through pygame (resized to each frame)."""

    def __init__(self, title: str, fps: float) -> None:
        import pygame

        super().__init__(title, fps)
        self._pygame = pygame
        pygame.display.init()
        self._screen: Any = None
        self._clock = pygame.time.Clock()

    def show(self, frame: NDArray[np.uint8]) -> None:
        pygame = self._pygame
        height, width = frame.shape[:2]
        if self._screen is None or self._screen.get_size() != (width, height):
            self._screen = pygame.display.set_mode((width, height))
            pygame.display.set_caption(self.title)
        self._screen.blit(pygame.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1))), (0, 0))
        pygame.event.pump()  # keeps the window responsive
        pygame.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        if self._screen is not None:
            self._pygame.display.quit()
            self._screen = None


class MatplotlibWindow(Window):
    """The window through matplotlib's pyplot (an interactive backend)."""

    def __init__(self, title: str, fps: float) -> None:
        import matplotlib.pyplot as plt

        super().__init__(title, fps)
        self._plt = plt
        self._figure, self._axes = plt.subplots(num=title)
        self._axes.set_axis_off()
        self._figure.subplots_adjust(0, 0, 1, 1)
        self._image: Any = None

    def show(self, frame: NDArray[np.uint8]) -> None:
        if self._image is None or self._image.get_array().shape != frame.shape:
            self._axes.clear()
            self._axes.set_axis_off()
            self._image = self._axes.imshow(frame)
        else:
            self._image.set_data(frame)
        self._figure.canvas.draw_idle()
        self._plt.pause(1.0 / self.fps)  # draws, runs the GUI's events, waits

    def close(self) -> None:
        if self._figure is not None:
            self._plt.close(self._figure)
            self._figure = None


def _interactive_matplotlib() -> tuple[bool, str]:
    """Whether matplotlib is installed with an interactive backend, and the backend's name."""
    try:
        import matplotlib
    except ImportError:
        return False, "(matplotlib is not installed)"
    backend = str(matplotlib.get_backend())
    try:
        from matplotlib.backends import BackendFilter, backend_registry

        batch = backend_registry.list_builtin(BackendFilter.NON_INTERACTIVE)
    except ImportError:  # matplotlib < 3.9
        from matplotlib import rcsetup

        batch = rcsetup.non_interactive_bk
    return backend.lower() not in {b.lower() for b in batch}, backend


def open_window(title: str, fps: float) -> Window:
    """A window for ``render_mode="human"``: pygame's where it is installed, else matplotlib's.

    :raises RuntimeError: where the process has no display, or neither toolkit can open a window.
    """
    if not display_available():
        raise RuntimeError(NO_DISPLAY)
    try:
        import pygame  # noqa: F401
    except ImportError:
        pass
    else:
        return PygameWindow(title, fps)
    interactive, backend = _interactive_matplotlib()
    if not interactive:
        raise RuntimeError(NO_TOOLKIT.format(backend=backend))
    return MatplotlibWindow(title, fps)
