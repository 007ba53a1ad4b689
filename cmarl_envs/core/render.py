"""A small off-screen canvas (Pillow) for ``rgb_array`` frames: no display needed.

Text uses Pillow's own default font (scalable where Pillow has FreeType, >= 10.1), drawn
with a contrasting outline so that labels stay legible over any background. Captions are
strips added under a frame, so they never hide what the frame shows.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

Color = tuple[int, int, int]
WHITE: Color = (255, 255, 255)
BLACK: Color = (0, 0, 0)
CAPTION_BACKGROUND: Color = (245, 245, 240)
CAPTION_TEXT: Color = (20, 20, 20)


@functools.lru_cache(maxsize=16)
def font(size: int = 12) -> Any:
    """Pillow's default font at ``size`` pixels (its fixed bitmap font on old or FreeType-less Pillow)."""
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: one bitmap size only
        return ImageFont.load_default()


def draw_text(
    draw: Any,
    xy: tuple[float, float],
    text: str,
    *,
    fill: Color = BLACK,
    size: int = 12,
    anchor: str = "la",
    halo: Color | None = WHITE,
) -> None:
    """Write ``text`` at pixel ``xy`` (Pillow ``anchor``), outlined in ``halo`` for contrast."""
    kwargs: dict[str, Any] = {"fill": fill, "font": font(size), "anchor": anchor}
    if halo is not None:
        kwargs.update(stroke_width=max(1, size // 7), stroke_fill=halo)
    draw.text(xy, text, **kwargs)


def wrap(items: Sequence[str], width: float, size: int, sep: str = "   ") -> list[str]:
    """Join ``items`` into lines no wider than ``width`` pixels (an item is never split)."""
    f = font(size)
    lines: list[str] = []
    line = ""
    for item in items:
        candidate = f"{line}{sep}{item}" if line else item
        if line and f.getlength(candidate) > width:
            lines.append(line)
            line = item
        else:
            line = candidate
    if line:
        lines.append(line)
    return lines


def add_caption(
    frame: NDArray[np.uint8],
    lines: Sequence[str],
    *,
    size: int = 13,
    background: Color = CAPTION_BACKGROUND,
    color: Color = CAPTION_TEXT,
) -> NDArray[np.uint8]:
    """``frame`` with a strip of text lines below it (same width; taller by the strip)."""
    from PIL import Image, ImageDraw

    if not lines:
        return frame
    pad, step = 4, size + 4
    h, w = frame.shape[:2]
    out = Image.new("RGB", (w, h + 2 * pad + step * len(lines)), background)
    out.paste(Image.fromarray(frame), (0, 0))
    draw = ImageDraw.Draw(out)
    for k, line in enumerate(lines):
        draw_text(draw, (pad + 2, h + pad + k * step), line, fill=color, size=size, halo=None)
    return np.asarray(out, dtype=np.uint8).copy()


def format_value(value: Any) -> str:
    """A context value in a few characters: floats to 3 significant digits, lists element-wise."""
    if isinstance(value, (list, tuple)):
        return "[" + " ".join(format_value(v) for v in value) + "]"
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.3g}"
    return str(value)


def context_lines(context: Mapping[str, Any], width: float, size: int = 12) -> list[str]:
    """The episode's context as ``name value`` items wrapped into caption lines.

    The schedule (a list of dicts) is left out: tasks with phases name the one in force.
    """
    items = [f"{k} {format_value(v)}" for k, v in context.items() if k != "schedule"]
    return wrap(items, width - 8, size)


class Canvas:
    """World coordinates in ``[-extent, extent]^2`` drawn onto a square RGB image.

    :param extent: half the side of the viewed square, in world units.
    :param size: the image side in pixels.
    :param center: the world point at the image centre.
    :param background: the image's colour before anything is drawn.
    """

    def __init__(
        self, extent: float, size: int = 400, center: tuple[float, float] = (0.0, 0.0), background: Color = WHITE
    ) -> None:
        from PIL import Image, ImageDraw  # imported here: rendering is optional

        self.image = Image.new("RGB", (size, size), background)
        self.draw = ImageDraw.Draw(self.image)
        self.scale = size / (2 * extent)
        self.size, self.center = size, center

    def px(self, p: Sequence[float]) -> tuple[float, float]:
        """World point to pixel (y up)."""
        return (
            (p[0] - self.center[0]) * self.scale + self.size / 2,
            self.size / 2 - (p[1] - self.center[1]) * self.scale,
        )

    def circle(self, p: Sequence[float], r: float, fill: Color | None, outline: Color | None = None) -> None:
        """A disc of world radius ``r`` (at least one pixel)."""
        x, y = self.px(p)
        rp = max(r * self.scale, 1.0)
        self.draw.ellipse([x - rp, y - rp, x + rp, y + rp], fill=fill, outline=outline)

    def label(self, p: Sequence[float], r: float, text: str, color: Color = BLACK, size: int = 13) -> None:
        """``text`` just above and right of a body of world radius ``r`` at ``p``, clear of the body."""
        x, y = self.px(p)
        off = max(r * self.scale, 1.0) * 0.75 + 1
        draw_text(self.draw, (x + off, y - off), text, fill=color, size=size, anchor="ld")

    def segment(self, a: Sequence[float], b: Sequence[float], width: float, fill: Color) -> None:
        """A line of world thickness ``width``."""
        self.draw.line([self.px(a), self.px(b)], fill=fill, width=max(int(width * self.scale), 1))

    def polygon(self, points: Sequence[Sequence[float]], fill: Color | None, outline: Color | None = None) -> None:
        """A filled (or outlined) polygon."""
        self.draw.polygon([self.px(p) for p in points], fill=fill, outline=outline)

    def frame(self) -> NDArray[np.uint8]:
        """The image as an ``HxWx3`` uint8 array."""
        return np.asarray(self.image, dtype=np.uint8).copy()
