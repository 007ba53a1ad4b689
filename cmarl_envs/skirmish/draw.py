"""A top-down numpy raster of one battle (no display, no extra dependency)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.skirmish.scenarios import MAP_SIZE
from cmarl_envs.skirmish.sim import RADIUS, Battle, max_hp

PIXELS = 256
BACKGROUND = (34, 40, 34)
TEAM_COLOURS = np.array([[70, 140, 255], [235, 80, 60]], float)


def draw_battle(bt: Battle, b: int, n_allies: int, labels: list[str]) -> NDArray[np.uint8]:
    """An ``HxWx3`` frame of battle ``b``: discs by team, brightness by health, type by ring."""
    scale = PIXELS / MAP_SIZE
    frame = np.empty((PIXELS, PIXELS, 3), np.uint8)
    frame[:] = BACKGROUND
    ys, xs = np.mgrid[0:PIXELS, 0:PIXELS]
    full = max_hp(bt.utype[b], bt.team)
    for j in np.flatnonzero(bt.alive[b]):  # rendering only: a loop over units is fine here
        cx, cy = bt.pos[b, j] * scale
        r = max(RADIUS[bt.utype[b, j]] * scale, 2.0)
        disc = (xs - cx) ** 2 + ((PIXELS - 1 - ys) - cy) ** 2 <= r**2
        health = 0.4 + 0.6 * bt.hp[b, j] / full[j]
        frame[disc] = (TEAM_COLOURS[int(bt.team[j])] * health).astype(np.uint8)
        core = (xs - cx) ** 2 + ((PIXELS - 1 - ys) - cy) ** 2 <= (r * 0.35) ** 2
        frame[core] = 60 * (1 + bt.utype[b, j] % 3)
    return frame
