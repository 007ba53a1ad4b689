"""A small off-screen canvas (Pillow) for ``rgb_array`` frames: no display needed."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

Color = tuple[int, int, int]


class Canvas:
    """World coordinates in ``[-extent, extent]^2`` drawn onto a square RGB image.

    :param extent: half the side of the viewed square, in world units.
    :param size: the image side in pixels.
    :param center: the world point at the image centre.
    """

    def __init__(self, extent: float, size: int = 400, center: tuple[float, float] = (0.0, 0.0)) -> None:
        from PIL import Image, ImageDraw  # imported here: rendering is optional

        self.image = Image.new("RGB", (size, size), (255, 255, 255))
        self.draw = ImageDraw.Draw(self.image)
        self.scale = size / (2 * extent)
        self.size, self.center = size, center

    def px(self, p: Sequence[float]) -> tuple[float, float]:
        """World point to pixel (y up)."""
        return (
            (p[0] - self.center[0]) * self.scale + self.size / 2,
            self.size / 2 - (p[1] - self.center[1]) * self.scale,
        )

    def circle(self, p: Sequence[float], r: float, fill: Color, outline: Color | None = None, label: str = "") -> None:
        """A disc of world radius ``r`` with an optional text label."""
        x, y = self.px(p)
        rp = max(r * self.scale, 1.0)
        self.draw.ellipse([x - rp, y - rp, x + rp, y + rp], fill=fill, outline=outline)
        if label:
            self.draw.text((x - 3, y - 5), label, fill=(0, 0, 0))

    def segment(self, a: Sequence[float], b: Sequence[float], width: float, fill: Color) -> None:
        """A line of world thickness ``width``."""
        self.draw.line([self.px(a), self.px(b)], fill=fill, width=max(int(width * self.scale), 1))

    def polygon(self, points: Sequence[Sequence[float]], fill: Color | None, outline: Color | None = None) -> None:
        """A filled (or outlined) polygon."""
        self.draw.polygon([self.px(p) for p in points], fill=fill, outline=outline)

    def frame(self) -> NDArray[np.uint8]:
        """The image as an ``HxWx3`` uint8 array."""
        return np.asarray(self.image, dtype=np.uint8).copy()
