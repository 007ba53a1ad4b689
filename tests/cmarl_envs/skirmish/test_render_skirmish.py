"""Skirmish frames: shape, and each drawn element following the state it shows (pixels at known places)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("PIL")

import cmarl_envs  # noqa: E402
from cmarl_envs.skirmish import draw, sim  # noqa: E402

STALKER, ZEALOT, COLOSSUS, MEDIVAC, MARINE = 3, 4, 5, 2, 0


def _duel(ally_type: int = STALKER):
    """protoss_5_vs_5 with ally 0 and enemy 0 alone, 3 apart (in range); the others dead in a row at the bottom."""
    env = cmarl_envs.make("protoss_5_vs_5", render_mode="rgb_array", permute_agents=False)
    n = env.task.n_allies
    env.reset(seed=0, options={"context": {"ally_type": [ally_type] * n, "enemy_type": [STALKER] * n}})
    bt = env.task.battle
    for j in range(bt.pos.shape[1]):
        bt.pos[0, j] = (2.0 + 3.0 * j, 2.0)
        if j not in (0, n):
            bt.hp[0, j] = 0.0
    bt.pos[0, 0], bt.pos[0, n] = (10.0, 20.0), (13.0, 20.0)
    return env


def _actions(env, first: int = 6, others: int = 1) -> dict[str, int]:
    """``first`` for agent_0 and ``others`` for the rest, each where its mask allows it (else its first allowed)."""
    masks = env.engine.action_masks()[0]
    want = [first] + [others] * (len(env.agents) - 1)
    return {
        a: (w if masks[i, w] else int(np.flatnonzero(masks[i])[0])) for i, (a, w) in enumerate(zip(env.agents, want))
    }


def _pixel(frame: np.ndarray, xy: tuple[float, float]) -> tuple[int, ...]:
    x, y = xy
    return tuple(int(c) for c in frame[int(round(y)), int(round(x))])


def test_frame_shape_and_dtype():
    env = cmarl_envs.make("zerg_10_vs_11", render_mode="rgb_array")
    env.reset(seed=1)
    frame = env.render()
    assert frame.shape == draw.FRAME_SHAPE and frame.dtype == np.uint8
    env.step(_actions(env, 1))
    assert env.render().shape == draw.FRAME_SHAPE


def test_health_bar_shrinks_after_a_hit():
    env = _duel()
    n = env.task.n_allies
    before = env.render()
    x0, y0, x1, y1 = draw.health_bar_box(STALKER, env.task.battle.pos[0, n])
    near_full = (x0 + 0.9 * (x1 - x0), (y0 + y1) / 2)
    assert _pixel(before, near_full) == draw.HEALTH_COLOUR
    # ally 0 attacks enemy 0 (slot 0) every step until the hit goes through the shield to the health
    for _ in range(30):
        env.step(_actions(env))
        if env.task.battle.hp[0, n] < sim.max_hp(env.task.battle.utype[0], env.task.battle.team)[n] * 0.85:
            break
    bt = env.task.battle
    assert bt.hp[0, n] < sim.HP[STALKER] * 0.85, "enemy 0 was hit"
    bt.pos[0, n] = (13.0, 20.0)  # the hit unit stays where the pixel is read (it may have walked)
    after = env.render()
    x0, y0, x1, y1 = draw.health_bar_box(STALKER, bt.pos[0, n])
    assert _pixel(after, (x0 + 0.9 * (x1 - x0), (y0 + y1) / 2)) == draw.BAR_BACK


def test_shield_bar_follows_the_shield():
    env = _duel()
    n = env.task.n_allies
    bt = env.task.battle
    x0, y0, x1, y1 = draw.health_bar_box(STALKER, bt.pos[0, n])
    probe = (x0 + 0.5 * (x1 - x0), (y0 + y1) / 2 - 4)
    assert _pixel(env.render(), probe) == draw.SHIELD_COLOUR
    bt.shield[0, n] = 0.2 * sim.SHIELD[STALKER]
    assert _pixel(env.render(), probe) == draw.BAR_BACK


def test_attack_line_for_the_step_and_dead_units_marked():
    env = _duel()
    n = env.task.n_allies
    env.render()
    env.step(_actions(env))
    frame = env.render()
    bt = env.task.battle
    kind, _, target = env.task._orders
    events = draw.step_events(bt, 0, kind[0], target[0], env.task.step_seconds, None)
    assert (0, n) in events.attacks, "ally 0 fired at enemy 0 in its first step (cooldown ready, in range)"
    assert (n, 0) in events.attacks, "the SMACv2 script's enemy 0 fired back at the closest agent"
    a, b = draw.px(bt.pos[0, 0]), draw.px(bt.pos[0, n])
    mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2 + 0.0)
    assert _pixel(frame, mid) in draw.SHOT_COLOURS
    env.step(_actions(env, 1))  # no new shot: cooldowns run
    events = draw.step_events(bt, 0, *[o[0] for o in env.task._orders[::2]], env.task.step_seconds, None)
    assert (0, n) not in events.attacks
    assert _pixel(frame, draw.px(bt.pos[0, 1])) == draw.DEAD_COLOUR, "a cross where a dead unit lies"


def test_colossus_line_splash_and_medivac_heal_are_drawn():
    env = _duel(COLOSSUS)
    n = env.task.n_allies
    env.step(_actions(env))
    kind, _, target = env.task._orders
    events = draw.step_events(env.task.battle, 0, kind[0], target[0], env.task.step_seconds, None)
    assert (0, n) in events.line_splashes
    env = cmarl_envs.make("terran_5_vs_5", render_mode="rgb_array", permute_agents=False)
    env.reset(seed=0, options={"context": {"ally_type": [MEDIVAC, MARINE, MARINE, MARINE, MARINE]}})
    bt = env.task.battle
    bt.pos[0, 0], bt.pos[0, 1] = (10.0, 10.0), (10.0, 8.5)  # the patient below: no bar or label between
    bt.hp[0, 1] = 20.0
    env.step(_actions(env, 6 + 1))  # the medivac heals ally 1
    kind, _, target = env.task._orders
    events = draw.step_events(bt, 0, kind[0], target[0], env.task.step_seconds, None)
    assert (0, 1) in events.heals
    frame = env.render()
    a, b = draw.px(bt.pos[0, 0]), draw.px(bt.pos[0, 1])
    gap = draw.unit_radius_px(MEDIVAC) + 4  # just outside the medivac's diamond, on the way to the patient
    u = (b[0] - a[0], b[1] - a[1])
    norm = float(np.hypot(*u))
    assert _pixel(frame, (a[0] + u[0] / norm * gap, a[1] + u[1] / norm * gap)) == draw.HEAL_COLOUR


def test_baneling_burst_needs_the_previous_frame():
    env = cmarl_envs.make("zerg_5_vs_5", render_mode="rgb_array", permute_agents=False)
    env.reset(seed=0, options={"context": {"ally_type": [8, 6, 6, 6, 6], "enemy_type": [6] * 5}})
    bt = env.task.battle
    bt.pos[0, 0], bt.pos[0, 5] = (10.0, 10.0), (10.8, 10.0)
    env.render()
    env.step(_actions(env))  # the baneling attacks: it bursts
    assert not bt.alive[0, 0]
    frame = env.render()
    x, y = draw.px(bt.pos[0, 0])
    r = float(sim.SPLASH_SIZE[8]) * draw.SCALE
    ring = [(x + r * np.cos(t), y + r * np.sin(t)) for t in np.linspace(0, 2 * np.pi, 16, endpoint=False)]
    assert sum(_pixel(frame, p) == draw.SPLASH_COLOUR for p in ring) >= 8


def test_agent_names_follow_the_permutation():
    env = cmarl_envs.make("protoss_5_vs_5", render_mode="rgb_array")
    env.reset(seed=3)
    labels = env.engine.entity_labels(0)
    assert sorted(labels) == [str(i) for i in range(5)]
    frame = env.render()
    bare = draw.draw_battle(env.task.battle, 0, 5, [""] * 5)
    x, y = draw.px(env.task.battle.pos[0, 0])
    r = draw.unit_radius_px(int(env.task.battle.utype[0, 0]))
    window = (slice(int(y) - 6, int(y) + 7), slice(int(x + r + 2), int(x + r + 14)))
    assert not np.array_equal(frame[window], bare[window]), "a label to the right of each agent's unit"
