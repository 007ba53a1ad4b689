"""A top-down frame of one battle (Pillow, no display): units, bars, the step's attacks.

The frame is :data:`MAP_PIXELS` square (the whole 32 x 32 map, :data:`SCALE` pixels per
unit of distance, a faint grid every 4 units) above a caption strip of
:data:`CAPTION_HEIGHT` pixels, so :data:`FRAME_SHAPE` in all. Each live unit is a disc
(a diamond for air units) in its team's colour (agents blue, the enemy red) with a letter
for its type (:data:`GLYPHS`), a health bar above it and, for shielded units, a shield bar
above that; each agent's unit carries its agent-name index ``k`` (``agent_k``) to its
right. A dead unit is a grey cross where it fell.

What happened in the last step is read from the state, nothing is recorded in the step
for it: a unit whose cooldown was restarted during the step fired, at the target of the
step's orders (a line in its team's light colour); a medivac ordered to heal a live unit
in reach that is not at full health healed it (a green line); a colossus's shot shows its line splash (an outlined
band across the shot at the target), a baneling that died in the step its burst (a
circle of its splash radius). Whether a baneling died *in this step* needs the previous
frame: :class:`BattleDrawer` remembers which units were alive when it last drew, so the
bursts appear when every step is rendered (as a GIF does).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.core.render import Color, draw_text, wrap
from cmarl_envs.skirmish import sim
from cmarl_envs.skirmish.scenarios import MAP_SIZE
from cmarl_envs.skirmish.units import UNIT_TYPES

SCALE = 16  # pixels per unit of distance
MAP_PIXELS = int(MAP_SIZE * SCALE)  # 512
CAPTION_HEIGHT = 44
FRAME_SHAPE = (MAP_PIXELS + CAPTION_HEIGHT, MAP_PIXELS, 3)
#: one letter per unit type (global type index), unique within a race.
GLYPHS = ("M", "A", "V", "S", "Z", "C", "L", "H", "B")
BACKGROUND: Color = (34, 40, 34)
GRID: Color = (46, 54, 46)
CAPTION_BACKGROUND: Color = (20, 22, 20)
CAPTION_TEXT: Color = (230, 230, 220)
TEAM_COLOURS: tuple[Color, Color] = ((70, 140, 255), (235, 80, 60))
SHOT_COLOURS: tuple[Color, Color] = ((170, 210, 255), (255, 175, 150))
HEAL_COLOUR: Color = (120, 255, 120)
SPLASH_COLOUR: Color = (255, 200, 60)
HEALTH_COLOUR: Color = (90, 220, 90)
SHIELD_COLOUR: Color = (90, 220, 255)
BAR_BACK: Color = (70, 70, 70)
DEAD_COLOUR: Color = (140, 140, 140)
MIN_RADIUS_PX = 7.0  # small units are drawn a little larger than life, so their letter fits


@dataclass
class StepEvents:
    """What the last step did, as pairs of unit indices of one battle.

    :param attacks: ``(attacker, target)`` for every unit that fired.
    :param heals: ``(medivac, patient)``.
    :param line_splashes: ``(colossus, target)`` for every colossus shot.
    :param bursts: banelings that died in the step (their attack or their death burst).
    """

    attacks: list[tuple[int, int]] = field(default_factory=list)
    heals: list[tuple[int, int]] = field(default_factory=list)
    line_splashes: list[tuple[int, int]] = field(default_factory=list)
    bursts: list[int] = field(default_factory=list)


def step_events(
    bt: sim.Battle,
    b: int,
    kind: NDArray[np.int64],
    target: NDArray[np.int64],
    step_seconds: float,
    was_alive: NDArray[np.bool_] | None,
) -> StepEvents:
    """The attacks, heals and splashes of battle ``b``'s last step, from its state and orders.

    Within a tick the kernel lowers a cooldown, fires if it is zero and then restarts it at
    the type's cooldown ``C``: a unit that fired in the step's ticks ends it with a cooldown
    of at least ``C - 7 dt``, one that did not with at most ``C - 8 dt``; the threshold lies
    between (every type's ``C`` exceeds a step, so a unit fires at most once a step).

    :param kind: ``[U]`` the step's orders (:data:`~cmarl_envs.skirmish.sim.ATTACK`, ...).
    :param target: ``[U]`` the step's order targets.
    :param step_seconds: game seconds per step (8 ticks).
    :param was_alive: ``[U]`` who was alive before the step, if known (for the bursts).
    """
    ev = StepEvents()
    utype, pos, alive = bt.utype[b], bt.pos[b], bt.alive[b]
    full = sim.max_hp(utype, bt.team)
    dt = step_seconds / sim.TICKS_PER_STEP
    threshold = sim.COOLDOWN[utype] - (sim.TICKS_PER_STEP - 0.5) * dt
    n = len(utype)
    for i in range(n):  # rendering only: a loop over units is fine here
        j, u = int(np.clip(target[i], 0, n - 1)), utype[i]
        if kind[i] == sim.ATTACK and j != i and sim.COOLDOWN[u] > 0 and bt.cooldown[b, i] > max(threshold[i], 0.0):
            ev.attacks.append((i, j))
            if sim.LINE_SPLASH[u]:
                ev.line_splashes.append((i, j))
        if kind[i] == sim.HEAL and j != i and alive[i] and alive[j] and bt.hp[b, j] < full[j]:
            reach = sim.REACH[u] + sim.RADIUS[u] + sim.RADIUS[utype[j]]
            if np.hypot(*(pos[j] - pos[i])) <= reach and bt.energy[b, i] > 0:
                ev.heals.append((i, j))
        if was_alive is not None and sim.SUICIDE[u] and was_alive[i] and not alive[i]:
            ev.bursts.append(i)
    return ev


class BattleDrawer:
    """Draws frames of one task's battles and remembers, per battle, who was alive at the last frame.

    :param n_allies: the agents' units are ``0 .. n_allies - 1``.
    :param scenario: the scenario's name, for the caption.
    """

    def __init__(self, n_allies: int, scenario: str) -> None:
        self.n_allies, self.scenario = n_allies, scenario
        self._last: dict[int, tuple[int, NDArray[np.bool_]]] = {}  # b -> (step, alive)

    def draw(
        self,
        bt: sim.Battle,
        b: int,
        labels: list[str],
        *,
        step: int,
        kind: NDArray[np.int64],
        target: NDArray[np.int64],
        step_seconds: float,
    ) -> NDArray[np.uint8]:
        """An ``HxWx3`` uint8 frame (:data:`FRAME_SHAPE`) of battle ``b`` after ``step`` steps.

        :param labels: ``labels[j]`` names ally unit ``j`` (its agent-name index).
        :param kind: ``[U]`` the last step's orders (ignored at step 0).
        :param target: ``[U]`` their targets.
        """
        last = self._last.get(b)
        was_alive = last[1] if last is not None and last[0] == step - 1 else None
        events = step_events(bt, b, kind, target, step_seconds, was_alive) if step > 0 else StepEvents()
        self._last[b] = (step, bt.alive[b].copy())
        return draw_battle(bt, b, self.n_allies, labels, events, self._caption(bt, b, step, step_seconds))

    def _caption(self, bt: sim.Battle, b: int, step: int, step_seconds: float) -> list[str]:
        n, alive = self.n_allies, bt.alive[b]
        head = (
            f"{self.scenario}   step {step} ({step * step_seconds:.1f} s)   "
            f"agents {int(alive[:n].sum())}/{n}   enemies {int(alive[n:].sum())}/{len(alive) - n}"
        )
        present = sorted(set(bt.utype[b].tolist()))
        legend = [f"{GLYPHS[t]} {UNIT_TYPES[t].name}" for t in present] + ["k = agent_k"]
        return [head, *wrap(legend, MAP_PIXELS - 10, 12)][:2]


def draw_battle(
    bt: sim.Battle,
    b: int,
    n_allies: int,
    labels: list[str],
    events: StepEvents | None = None,
    caption: list[str] | None = None,
) -> NDArray[np.uint8]:
    """An ``HxWx3`` uint8 frame (:data:`FRAME_SHAPE`) of battle ``b`` with ``events`` and ``caption``."""
    from PIL import Image, ImageDraw

    image = Image.new("RGB", (FRAME_SHAPE[1], FRAME_SHAPE[0]), BACKGROUND)
    draw = ImageDraw.Draw(image)
    for k in range(1, int(MAP_SIZE) // 4):
        c = k * 4 * SCALE
        draw.line([(c, 0), (c, MAP_PIXELS)], fill=GRID)
        draw.line([(0, c), (MAP_PIXELS, c)], fill=GRID)
    utype, pos, alive, team = bt.utype[b], bt.pos[b], bt.alive[b], bt.team
    events = events or StepEvents()
    for j in np.flatnonzero(~alive):  # the dead under everything
        x, y = px(pos[j])
        draw.line([(x - 5, y - 5), (x + 5, y + 5)], fill=DEAD_COLOUR, width=2)
        draw.line([(x - 5, y + 5), (x + 5, y - 5)], fill=DEAD_COLOUR, width=2)
    _draw_events(draw, bt, b, events)
    full = sim.max_hp(utype, team)
    for j in np.flatnonzero(alive):
        _draw_unit(draw, int(utype[j]), pos[j], int(team[j]), bt.hp[b, j] / full[j], bt.shield[b, j], labels, j)
    draw.rectangle([0, MAP_PIXELS, FRAME_SHAPE[1], FRAME_SHAPE[0]], fill=CAPTION_BACKGROUND)
    for k, line in enumerate(caption or []):
        draw_text(draw, (6, MAP_PIXELS + 5 + 18 * k), line, fill=CAPTION_TEXT, size=13, halo=None)
    return np.asarray(image, dtype=np.uint8).copy()


def px(p: NDArray[np.float64]) -> tuple[float, float]:
    """Map point to pixel (y up)."""
    return float(p[0]) * SCALE, MAP_PIXELS - float(p[1]) * SCALE


def unit_radius_px(utype: int) -> float:
    """The drawn radius of a unit type, in pixels."""
    return max(float(sim.RADIUS[utype]) * SCALE, MIN_RADIUS_PX)


def health_bar_box(utype: int, p: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """``(x0, y0, x1, y1)`` of the health bar of a unit of type ``utype`` at ``p``; the shield bar is above it."""
    x, y = px(p)
    r = unit_radius_px(utype)
    half = max(r, 9.0)
    return x - half, y - r - 6, x + half, y - r - 3


def _draw_unit(
    draw: object, u: int, p: NDArray[np.float64], team: int, health: float, shield: float, labels: list[str], j: int
) -> None:
    x, y = px(p)
    r = unit_radius_px(u)
    colour = TEAM_COLOURS[team]
    if sim.AIR[u]:
        draw.polygon([(x, y - r - 2), (x + r + 2, y), (x, y + r + 2), (x - r - 2, y)], fill=colour, outline=(0, 0, 0))
    else:
        draw.ellipse([x - r, y - r, x + r, y + r], fill=colour, outline=(0, 0, 0))
    draw_text(draw, (x, y), GLYPHS[u], fill=(255, 255, 255), size=int(min(max(r * 1.4, 10), 16)), anchor="mm",
              halo=(0, 0, 0))  # fmt: skip
    x0, y0, x1, y1 = health_bar_box(u, p)
    _bar(draw, (x0, y0, x1, y1), health, HEALTH_COLOUR)
    full_shield = float(sim.SHIELD[u])
    if full_shield > 0:
        _bar(draw, (x0, y0 - 4, x1, y1 - 4), shield / full_shield, SHIELD_COLOUR)
    if team == 0 and labels[j]:
        draw_text(draw, (x + r + 3, y), labels[j], fill=(255, 255, 120), size=14, anchor="lm", halo=(0, 0, 0))


def _bar(draw: object, box: tuple[float, float, float, float], fraction: float, colour: Color) -> None:
    x0, y0, x1, y1 = box
    draw.rectangle([x0, y0, x1, y1], fill=BAR_BACK)
    f = float(np.clip(fraction, 0.0, 1.0))
    if f > 0:
        draw.rectangle([x0, y0, x0 + (x1 - x0) * f, y1], fill=colour)


def _draw_events(draw: object, bt: sim.Battle, b: int, ev: StepEvents) -> None:
    pos, utype, team = bt.pos[b], bt.utype[b], bt.team
    for i, j in ev.attacks:
        draw.line([px(pos[i]), px(pos[j])], fill=SHOT_COLOURS[int(team[i])], width=2)
    for i, j in ev.heals:
        draw.line([px(pos[i]), px(pos[j])], fill=HEAL_COLOUR, width=3)
    for i, j in ev.line_splashes:  # SC2's colossus band: 2 x 1.4 across the shot, 2 x 0.15 along it
        shot = pos[j] - pos[i]
        along = shot / max(float(np.hypot(*shot)), 1e-9)
        across = np.array([-along[1], along[0]])
        w, d = float(sim.SPLASH_SIZE[utype[i]]), sim.LINE_DEPTH
        corners = [pos[j] + sa * w * across + sd * d * along for sa, sd in ((1, 1), (1, -1), (-1, -1), (-1, 1))]
        draw.polygon([px(c) for c in corners], outline=SPLASH_COLOUR, width=2)
    for i in ev.bursts:
        x, y = px(pos[i])
        r = float(sim.SPLASH_SIZE[utype[i]]) * SCALE
        draw.ellipse([x - r, y - r, x + r, y + r], outline=SPLASH_COLOUR, width=2)
