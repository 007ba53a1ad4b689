"""Skirmish mechanics on scripted set-ups: a state, fixed orders, the exact effect."""

from __future__ import annotations

import numpy as np
import pytest
from battles import battle, orders

import cmarl_envs
from cmarl_envs.skirmish import sim, units
from cmarl_envs.skirmish.sim import ATTACK, DT, HEAL, MOVE, STOP

M, R = units.MARINE.index, units.MARAUDER.index


def shots_to_kill(attacker, victim, ticks=2000):
    bt = battle([attacker.index, victim.index], [[10, 10], [13, 10]])
    hp, shots = bt.hp[0, 1] + bt.shield[0, 1], 0
    for t in range(ticks):
        sim.step(bt, *orders([ATTACK, STOP], [1, 0]), ticks=1)
        left = bt.hp[0, 1] + bt.shield[0, 1]
        shots += left < hp
        hp = left
        if hp <= 0:
            return shots, t + 1
    raise AssertionError("the victim survived")


def test_marine_needs_eight_shots_for_a_marine_at_its_cooldown():
    shots, ticks = shots_to_kill(units.MARINE, units.MARINE)
    assert shots == 8  # ceil(45 / 6), no armor
    per_shot = int(np.ceil(units.MARINE.cooldown / DT))  # 14 game loops
    assert per_shot == 14
    assert ticks == 7 * per_shot + 1


@pytest.mark.parametrize(
    ("attacker", "victim", "shots"),
    [
        (units.MARINE, units.MARAUDER, 25),  # 125 / (6 - 1 armor)
        (units.MARAUDER, units.STALKER, 9),  # 4 x 20 on shields, then 5 x (20 - 1) on 80 hp
        (units.ZERGLING, units.MARINE, 9),  # 45 / 5
        (units.HYDRALISK, units.MARINE, 4),  # 45 / 12
        (units.ZERGLING, units.ZERGLING, 8),  # 35 / 5 is 7, but the victim regenerates 0.38 hp/s
    ],
)
def test_shots_to_kill_follow_damage_bonus_and_armor(attacker, victim, shots):
    assert shots_to_kill(attacker, victim)[0] == shots


def test_shields_absorb_first_then_regenerate_after_a_pause():
    bt = battle([M, units.ZEALOT.index], [[10, 10], [13, 10]])
    sim.step(bt, *orders([ATTACK, STOP], [1, 0]), ticks=1)
    assert bt.shield[0, 1] == 50 - 6 and bt.hp[0, 1] == 100
    per_shot = int(np.ceil(units.MARINE.cooldown / DT))
    for _ in range(8):  # 9 shots in all: 50 shield, then 4 reaches hit points, less 1 armor
        sim.step(bt, *orders([ATTACK, STOP], [1, 0]), ticks=per_shot)
    assert bt.shield[0, 1] == 0
    assert bt.hp[0, 1] == pytest.approx(100 - (9 * 6 - 50 - 1))
    # 10 game seconds (7.14 s, 160 game loops) after the last damage shields regenerate, 2 per game second
    delay = round(units.SHIELD_REGEN_DELAY / DT)
    assert delay == 160 and units.SHIELD_REGEN == pytest.approx(2.8)
    hold = orders([STOP, STOP], [0, 0])
    sim.step(bt, *hold, ticks=delay - 20)
    assert bt.shield[0, 1] == 0, "no regeneration within 10 game seconds of the last damage"
    sim.step(bt, *hold, ticks=40)
    since, regen_ticks = DT, 0  # the tick of the last shot ended DT after it
    for _ in range(delay + 20):  # the same sums the kernel makes
        since += DT
        regen_ticks += since >= units.SHIELD_REGEN_DELAY
    assert regen_ticks in (20, 21, 22)
    assert bt.shield[0, 1] == pytest.approx(units.SHIELD_REGEN * DT * regen_ticks, abs=1e-9)
    assert bt.hp[0, 1] == pytest.approx(100 - 3), "Protoss hit points do not regenerate"


def test_medivac_heals_an_ally_and_spends_energy():
    bt = battle([M, units.MEDIVAC.index, M], [[10, 10], [12, 10], [30, 30]], n_allies=2)
    bt.hp[0, 0] = 20.0
    sim.step(bt, *orders([STOP, HEAL, STOP], [0, 0, 0]), ticks=28)  # 1.25 s
    healed = units.MEDIVAC.damage * 28 * DT  # 12.6 hit points per second
    assert bt.hp[0, 0] == pytest.approx(20 + healed)
    spent = units.MEDIVAC_ENERGY_START + units.MEDIVAC_ENERGY_REGEN * 28 * DT - bt.energy[0, 1]
    assert spent == pytest.approx(healed / units.HEAL_PER_ENERGY)
    sim.step(bt, *orders([STOP, HEAL, STOP], [0, 0, 0]), ticks=64)
    assert bt.hp[0, 0] == 45.0, "never above full health"


def test_baneling_splash_hits_every_enemy_within_its_radius_and_kills_it():
    b = units.BANELING.index
    # ally baneling at x=10; enemies at distance 0.6 (target), 1.5, 2.1, 2.6; an ally at 1.0
    pos = [[10, 10], [10, 11], [10.6, 10], [11.5, 10], [10, 7.9], [12.6, 10]]
    bt = battle([b, M, M, M, M, M], pos, n_allies=2)
    sim.step(bt, *orders([ATTACK, STOP, STOP, STOP, STOP, STOP], [2, 0, 0, 0, 0, 0]), ticks=1)
    per_hit = units.BANELING.damage + units.BANELING.bonus  # vs light
    assert bt.hp[0, 0] == 0, "the baneling dies in its attack"
    assert bt.hp[0, 1] == 45, "no friendly fire"
    np.testing.assert_allclose(bt.hp[0, 2:5], 45 - per_hit)
    assert bt.hp[0, 5] == 45, "outside the radius"


def test_colossus_line_splash_hits_across_the_shot_not_behind():
    c = units.COLOSSUS.index
    pos = [[10, 10], [16, 10], [16, 11.2], [17.2, 10]]  # target, beside it across the shot, behind it
    bt = battle([c, M, M, M], pos)
    sim.step(bt, *orders([ATTACK, STOP, STOP, STOP], [1, 0, 0, 0]), ticks=1)
    per_attack = 2 * (units.COLOSSUS.damage + units.COLOSSUS.bonus)  # marines are light
    np.testing.assert_allclose(bt.hp[0, 1:], [45 - per_attack, 45 - per_attack, 45])


def test_melee_unit_walks_to_its_target_then_hits():
    bt = battle([units.ZEALOT.index, M], [[10, 10], [11.9, 10]])
    sim.step(bt, *orders([ATTACK, STOP], [1, 0]), ticks=1)
    assert bt.hp[0, 1] == 45 and bt.pos[0, 0, 0] > 10, "out of reach: it approaches"
    sim.step(bt, *orders([ATTACK, STOP], [1, 0]), ticks=8)
    assert bt.hp[0, 1] == 45 - 2 * 8


def test_no_attack_out_of_range():
    bt = battle([M, M], [[10, 10], [16.0, 10]])  # 6 > 5 + 0.75 reach
    sim.step(bt, *orders([STOP, STOP], [0, 0]), ticks=16)
    assert bt.hp[0, 1] == 45
    env = cmarl_envs.make("terran_5_vs_5", permute_agents=False)
    ctx = {"ally_type": [M] * 5, "enemy_type": [M] * 5, "layout": 0, "layout_seed": 3}
    _, infos = env.reset(options={"context": ctx})
    task = env.task
    _, dist = task.battle.distances()
    for i in range(5):
        mask = infos[f"agent_{i}"]["action_mask"]
        np.testing.assert_array_equal(mask[6:11].astype(bool), dist[0, i, 5:] <= units.MARINE.shoot_range)
        assert mask[0] == 0 and mask[1] == 1
    far = int(np.argmax(dist[0, 0, 5:]))
    with pytest.raises(ValueError, match="masked out"):
        env.step({a: (6 + far if a == "agent_0" else 1) for a in env.agents})


def test_units_collide_and_stay_on_the_map():
    z = units.ZEALOT.index
    bt = battle([z, z, M], [[5, 5], [5.2, 5], [0.5, 20]], n_allies=2)
    kind, direction = np.array([[STOP, STOP, MOVE]]), np.array([[0, 0, 3]])  # the marine walks west
    sim.step(bt, kind, direction, np.zeros((1, 3), np.int64), ticks=16)
    assert np.linalg.norm(bt.pos[0, 0] - bt.pos[0, 1]) >= 2 * units.ZEALOT.radius - 1e-6
    assert bt.pos[0, 2, 0] == pytest.approx(units.MARINE.radius)


def test_medivac_slots_point_at_allies_and_the_dead_only_no_op():
    env = cmarl_envs.make("terran_5_vs_5", permute_agents=False)
    med = units.MEDIVAC.index
    ctx = {"ally_type": [M, med, M, M, M], "enemy_type": [M] * 5, "layout": 1, "layout_seed": 5}
    _, infos = env.reset(options={"context": ctx})
    mask = infos["agent_1"]["action_mask"]
    assert mask[6 + 1] == 0, "no healing itself"
    assert mask[[6, 8, 9, 10]].all(), "the other allies stand next to it in the surrounded layout"
    env.task.battle.hp[0, 0] = 0.0
    assert env.engine.action_masks()[0, 0].tolist() == [1] + [0] * 10
    assert env.engine.action_masks()[0, 1, 6] == 0, "no healing the dead"
