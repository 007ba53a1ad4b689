"""Skirmish against SMACv2's map and script (issue 16): heals, bursts, regeneration, clock, stats, enemy, quirk.

Every mechanic is checked on the compiled kernel and on the numpy reference alike.
"""

from __future__ import annotations

import numpy as np
import pytest
from battles import battle, orders

import cmarl_envs
from cmarl_envs.core.engine import ContextualBatch
from cmarl_envs.skirmish import sim, sim_reference, units
from cmarl_envs.skirmish.env import SkirmishTask
from cmarl_envs.skirmish.env_reference import NumpySkirmishTask
from cmarl_envs.skirmish.sim import ATTACK, DT, HEAL, MOVE, STOP

M, R, MED = units.MARINE.index, units.MARAUDER.index, units.MEDIVAC.index
Z, H, BANE = units.ZERGLING.index, units.HYDRALISK.index, units.BANELING.index
STEPPERS = {"compiled": sim.step, "numpy": sim_reference.step}
TASKS = {"compiled": SkirmishTask, "numpy": NumpySkirmishTask}


# ------------------------------------------------------------------------------------ the heal bug
@pytest.mark.parametrize("stepper", list(STEPPERS))
def test_a_healed_unit_whose_health_reaches_zero_dies(stepper):
    step = STEPPERS[stepper]
    # an ally marine at 5 hp under its medivac's heal; an enemy marauder's shot (10) kills it
    bt = battle([M, MED, R], [[10, 10], [11, 10], [14, 10]], n_allies=2)
    bt.hp[0, 0] = 5.0
    step(bt, *orders([STOP, HEAL, ATTACK], [0, 0, 0]), ticks=1)
    assert bt.hp[0, 0] == 0.0, "the heal of the tick it died in must not bring it back"
    step(bt, *orders([STOP, HEAL, ATTACK], [0, 0, 0]), ticks=sim.TICKS_PER_STEP)
    assert bt.hp[0, 0] == 0.0 and bt.energy[0, 1] > units.MEDIVAC_ENERGY_START, "no healing the dead"


@pytest.mark.parametrize("stepper", list(STEPPERS))
def test_a_marine_under_heal_and_three_marauders_dies(stepper):
    step = STEPPERS[stepper]
    bt = battle([M, MED, R, R, R], [[10, 10], [11, 10], [14, 9], [14, 10], [14, 11]], n_allies=2)
    steps = 0
    while bt.hp[0, 0] > 0 and steps < 14:  # 5 s
        step(bt, *orders([STOP, HEAL, ATTACK, ATTACK, ATTACK], [0, 0, 0, 0, 0]))
        steps += 1
    assert bt.hp[0, 0] == 0, "it died"
    assert steps <= 5, "in under two seconds: 45 hp against 3 x 10 per 1.07 s, healed 12.6 per s"


# ------------------------------------------------------------------------------------ banelings
@pytest.mark.parametrize("stepper", list(STEPPERS))
def test_a_baneling_killed_bursts_on_the_enemies_around_it(stepper):
    step = STEPPERS[stepper]
    # ally baneling at 1 hp; enemy marines at 1.0 (shooting it), 1.9 and 3.5 from it
    bt = battle([BANE, M, M, M], [[10, 10], [11, 10], [10, 11.9], [13.5, 10]])
    bt.hp[0, 0] = 1.0
    step(bt, *orders([STOP, ATTACK, STOP, STOP], [0, 0, 0, 0]), ticks=1)
    per_hit = units.BANELING.damage + units.BANELING.bonus  # vs light
    assert bt.hp[0, 0] == 0
    np.testing.assert_allclose(bt.hp[0, 1:], [45 - per_hit, 45 - per_hit, 45])


@pytest.mark.parametrize("stepper", list(STEPPERS))
def test_bursts_chain_through_banelings_they_kill(stepper):
    step = STEPPERS[stepper]
    # ally baneling at 1 hp shot by an enemy marine; an enemy baneling at 1 hp beside it bursts in turn
    bt = battle([BANE, M, M, BANE], [[10, 10], [9, 10], [11, 10], [10, 11]], n_allies=2)
    bt.hp[0, [0, 3]] = 1.0
    step(bt, *orders([STOP, STOP, ATTACK, STOP], [0, 0, 0, 0]), ticks=1)
    per_hit = units.BANELING.damage + units.BANELING.bonus
    assert bt.hp[0, 0] == 0 and bt.hp[0, 3] == 0
    assert bt.hp[0, 2] == 45 - per_hit, "hit by the ally baneling's burst"
    assert bt.hp[0, 1] == 45 - per_hit, "hit by the enemy baneling's burst"


# ---------------------------------------------------------------------------- clock and regeneration
def test_a_step_is_eight_game_loops_at_faster_speed():
    assert sim.TICKS_PER_STEP == 8 and sim.DT == pytest.approx(1 / 22.4)
    assert sim.STEP_SECONDS == pytest.approx(8 / 22.4) and round(sim.STEP_SECONDS, 3) == 0.357
    for stepper in STEPPERS.values():
        bt = battle([M, M], [[10, 10], [30, 30]])
        stepper(bt, *orders([MOVE, STOP], [0, 0], direction=[0, 0]))
        assert bt.pos[0, 0, 1] - 10 == pytest.approx(units.MARINE.speed * 8 / 22.4), "3.15 per second"


@pytest.mark.parametrize("stepper", list(STEPPERS))
def test_cooldowns_and_shields_run_in_game_time(stepper):
    step = STEPPERS[stepper]
    bt = battle([M, units.ZEALOT.index], [[10, 10], [13, 10]])
    fired = []
    for t in range(40):
        before = bt.shield[0, 1]
        step(bt, *orders([ATTACK, STOP], [1, 0]), ticks=1)
        fired += [t] if bt.shield[0, 1] < before else []
    assert np.diff(fired).tolist() == [14, 14], "0.61 s between shots: 14 game loops"
    bt = battle([units.ZEALOT.index, M], [[10, 10], [30, 30]])
    bt.shield[0, 0] = 0.0
    hold = orders([STOP, STOP], [0, 0])
    for _ in range(19):
        step(bt, *hold)
    assert bt.shield[0, 0] == 0, "10 game seconds (20 steps) without damage before shields regenerate"
    for _ in range(6):
        step(bt, *hold)
    # regeneration from game loop 160 to 200: 41 loops at 2 per game second, one shield a step
    assert bt.shield[0, 0] == pytest.approx(41 * 2.8 / 22.4, abs=2.8 / 22.4 + 1e-9)


@pytest.mark.parametrize("stepper", list(STEPPERS))
def test_zerg_units_regenerate_health_and_others_do_not(stepper):
    step = STEPPERS[stepper]
    bt = battle([Z, H, M, BANE], [[5, 5], [10, 10], [15, 15], [30, 30]], n_allies=3)
    bt.hp[0, :3] = [20.0, 50.0, 20.0]
    hold = orders([STOP] * 4, [0] * 4)
    for _ in range(14):  # 5 s
        step(bt, *hold)
    per_second = 0.2734 * 1.4
    np.testing.assert_allclose(bt.hp[0, :3], [20 + 112 * DT * per_second, 50 + 112 * DT * per_second, 20.0])
    for _ in range(500):
        step(bt, *hold)
    np.testing.assert_array_equal(bt.hp[0, :3], [35, 80, 20]), "up to the full health of the agents' copies"


def test_step_seconds_keeps_the_first_release_clock():
    for name, kwargs, seconds in (("faster", {}, 8 / 22.4), ("v0", {"step_seconds": 0.5}, 0.5)):
        env = cmarl_envs.make("terran_5_vs_5", permute_agents=False, **kwargs)
        ctx = {"ally_type": [M] * 5, "enemy_type": [M] * 5, "layout": 0, "layout_seed": 3}
        env.reset(options={"context": ctx})
        env.task.battle.pos[0, 0] = [8.0, 4.0]  # nobody near it
        env.step({a: (2 if a == "agent_0" else 1) for a in env.agents})
        assert env.task.battle.pos[0, 0, 1] - 4.0 == pytest.approx(3.15 * seconds), name
    with pytest.raises(ValueError, match="step_seconds"):
        cmarl_envs.make("terran_5_vs_5", step_seconds=0)


# ------------------------------------------------------------------------------------ stats
def test_the_agents_hydralisk_has_80_health_the_enemys_90():
    assert units.HYDRALISK.hp == 90 and units.HYDRALISK.hp_of_agents == 80
    env = cmarl_envs.make("zerg_5_vs_5", permute_agents=False)
    obs, _ = env.reset(options={"context": {"ally_type": [H] * 5, "layout": 0}})
    np.testing.assert_array_equal(env.task.battle.hp[0], [80] * 5 + [90] * 5)
    own = 4 + 5 * 8 + 4 * 8  # own block of a Zerg 5_vs_5 observation: health first
    assert obs["agent_0"][own] == 1.0, "full health of the agents' copy"


@pytest.mark.parametrize("stepper", list(STEPPERS))
def test_the_agents_medivac_flies_at_3_85_the_enemys_at_3_5(stepper):
    step = STEPPERS[stepper]
    bt = battle([MED, MED], [[10, 10], [20, 10]])
    step(bt, *orders([MOVE, MOVE], [0, 0], direction=[0, 0]))
    moved = bt.pos[0, :, 1] - 10
    np.testing.assert_allclose(moved, np.array([3.85, 3.5]) * sim.STEP_SECONDS)


# ------------------------------------------------------------------------------------ the enemy
def _terran_battle(task_name: str, allies, enemies, difficulty: str = "smacv2", **kwargs):
    task = TASKS[task_name](1, scenario="terran_5_vs_5", difficulty=difficulty, **kwargs)
    eng = ContextualBatch(task, permute_agents=False)
    ctx = {"ally_type": allies, "enemy_type": enemies, "layout": 0, "layout_seed": 1}
    eng.reset([0], seeds=[0], pinned=[ctx])
    return task, eng


def _hold(task, eng):
    """One step with every live agent stopped."""
    eng.step(np.where(task.battle.alive[:, :5], 1, 0))


@pytest.mark.parametrize("task_name", list(TASKS))
def test_the_enemy_keeps_its_target_until_it_dies(task_name):
    task, eng = _terran_battle(task_name, [R] * 5, [M] * 5)
    bt = task.battle
    bt.pos[0, :5] = [[10, 16], [2, 2], [2, 30], [2, 24], [2, 8]]  # ally 0 is the closest to enemy 5
    bt.pos[0, 5:] = [[20, 16], [30, 2], [30, 30], [30, 24], [30, 8]]
    _hold(task, eng)
    assert task.held[0, 5] == 0
    bt.pos[0, 1] = bt.pos[0, 5] + [0.0, 1.5]  # ally 1 is now far closer: the order stands
    for _ in range(3):
        _hold(task, eng)
        assert task.held[0, 5] == 0
    bt.hp[0, 0] = 0.0  # its target dies: the next order goes to the closest ally, anywhere on the map
    _hold(task, eng)
    assert task.held[0, 5] == 1
    assert all(task.held[0, j] in (1, 2, 3, 4) for j in range(6, 10)), "every idle enemy attacks someone"


@pytest.mark.parametrize("task_name", list(TASKS))
def test_the_heuristic_enemy_retargets_every_step(task_name):
    task, eng = _terran_battle(task_name, [R] * 5, [M] * 5, difficulty="normal")
    bt = task.battle
    bt.pos[0, :5] = [[14, 16], [2, 2], [2, 30], [2, 24], [2, 8]]
    bt.pos[0, 5:] = [[18, 16], [30, 2], [30, 30], [30, 24], [30, 8]]
    _hold(task, eng)
    kind, _, target = task._orders if task_name == "compiled" else task.orders(np.ones((1, 5), np.int64))
    assert kind[0, 5] == ATTACK and target[0, 5] == 0
    bt.pos[0, 1] = bt.pos[0, 5] + [0.0, 1.0]
    _hold(task, eng)
    kind, _, target = task._orders if task_name == "compiled" else task.orders(np.ones((1, 5), np.int64))
    assert target[0, 5] == 1, "the closest in range, this step"


@pytest.mark.parametrize("task_name", list(TASKS))
def test_enemy_medivacs_stay_idle(task_name):
    allies = [M, M, MED, M, M]
    task, eng = _terran_battle(task_name, allies, allies)
    bt = task.battle
    j = 5 + 2  # the enemy medivac
    bt.hp[0, 5] = 10.0  # a damaged enemy marine beside it
    bt.pos[0, 5] = bt.pos[0, j] + [0.5, 0.0]
    start = bt.pos[0, j].copy()
    for _ in range(5):
        _hold(task, eng)
        assert task.held[0, j] == -1
        np.testing.assert_array_equal(bt.pos[0, j], start)
    assert bt.hp[0, 5] <= 10.0, "never healed"
    assert bt.energy[0, j] > units.MEDIVAC_ENERGY_START
    task, eng = _terran_battle(task_name, allies, allies, difficulty="normal")  # the first release's enemy heals
    task.battle.hp[0, 5] = 10.0
    task.battle.pos[0, 5] = task.battle.pos[0, j] + [0.5, 0.0]
    _hold(task, eng)
    assert task.battle.hp[0, 5] > 10.0


# --------------------------------------------------------------------------- the observation quirk
def _enemy_blocks(obs: np.ndarray, m: int = 5, f: int = 8) -> np.ndarray:
    return obs[..., 4 : 4 + m * f].reshape(*obs.shape[:-1], m, f)


@pytest.mark.parametrize("task_name", list(TASKS))
def test_smacv2_observation_quirk_hides_enemies_before_an_unspotted_one(task_name):
    seen = {}
    for quirk in (False, True):
        task, eng = _terran_battle(task_name, [M] * 5, [M] * 5, smacv2_observation_quirk=quirk)
        bt = task.battle
        bt.pos[0, :5] = [[8, 14], [8, 15], [8, 16], [8, 17], [8, 18]]
        bt.pos[0, 5:] = [[12, 14], [12, 15], [12, 16], [12, 17], [30, 30]]  # enemy 4 far from everyone
        bt.hp[0, 9] = 0.0  # and dead: un-spotted every step
        _hold(task, eng)
        seen[quirk] = _enemy_blocks(eng.observations()[0])  # [n, m, f]
        assert not seen[quirk][:, 4].any(), "the dead show nothing"
    assert (seen[False][:, :4, 1] > 0).all(), "every agent sees enemies 0-3"
    assert not seen[True][:, :4].any(), "the quirk wipes them, for every agent"
    np.testing.assert_array_equal(task.cut[0], [5] * 5)


@pytest.mark.parametrize("task_name", list(TASKS))
def test_an_enemy_spotted_by_one_agent_is_spotted_for_all(task_name):
    task, eng = _terran_battle(task_name, [M] * 5, [M] * 5, smacv2_observation_quirk=True)
    bt = task.battle
    bt.pos[0, :5] = [[8, 14], [8, 15], [8, 16], [8, 17], [24, 24]]  # agent 4 stands near enemy 4
    bt.pos[0, 5:] = [[12, 14], [12, 15], [12, 16], [12, 17], [30, 30]]
    _hold(task, eng)  # the pass after this step spots every enemy (an agent processed early may lose some)
    assert task.spotter[0, 4] == 4 and (task.spotter[0, :4] >= 0).all()
    _hold(task, eng)  # now every enemy has a live spotter: nobody loses any
    np.testing.assert_array_equal(task.cut[0], [0] * 5)
    enemies = _enemy_blocks(eng.observations()[0])
    assert enemies[:4, :4, 0].all() and enemies[4, 4, 1] > 0
    with pytest.raises(ValueError, match="smacv2_observation_quirk"):
        SkirmishTask(1, smacv2_observation_quirk="yes")  # type: ignore[arg-type]
