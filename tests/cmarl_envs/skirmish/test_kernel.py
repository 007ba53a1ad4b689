"""The compiled kernel and env against numpy references, bit for bit.

Three references: the kernel as first written, tick by tick (below, unchanged but for names
and for the mechanics issue 16 added: heals only on the living, baneling death bursts, Zerg
regeneration, the agents' copies' health and speed; it recomputes everything every tick);
the optimised numpy kernel that replaced it (:mod:`cmarl_envs.skirmish.sim_reference`); and
the numpy env step and getters (:class:`cmarl_envs.skirmish.env_reference.NumpySkirmishTask`),
with the enemy AIs and SMACv2's spotting (:mod:`cmarl_envs.skirmish.spotting`). The compiled code
(:mod:`cmarl_envs.skirmish._kernel`, behind :func:`cmarl_envs.skirmish.sim.step` and
:class:`~cmarl_envs.skirmish.env.SkirmishTask`) must agree with them exactly: the same bits,
on random battles of every unit type and on episodes of every scenario.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from numpy.typing import NDArray

from cmarl_envs.core.engine import ContextualBatch
from cmarl_envs.skirmish import _kernel, sim, sim_reference
from cmarl_envs.skirmish import units as U
from cmarl_envs.skirmish.env import SkirmishTask
from cmarl_envs.skirmish.env_reference import NumpySkirmishTask
from cmarl_envs.skirmish.scenarios import MAP_SIZE, SCENARIOS
from cmarl_envs.skirmish.sim import (
    AIR,
    ARMOR,
    ARMORED,
    ATTACK,
    BONUS,
    BONUS_ARMORED,
    BONUS_LIGHT,
    COOLDOWN,
    DAMAGE,
    DIRECTIONS,
    DT,
    HEAL,
    HEALS,
    HITS,
    LIGHT,
    LINE_DEPTH,
    LINE_SPLASH,
    MOVE,
    RADIUS,
    RADIUS_SPLASH,
    REACH,
    REGEN,
    SHIELD,
    SPLASH_SIZE,
    SUICIDE,
    Battle,
    max_hp,
    speed,
)

FIELDS = ("pos", "hp", "shield", "cooldown", "energy", "since_damage")


def assert_same_values(ours: Battle, ref: Battle, what: str) -> None:
    """Every state array of the two battles equal in value (-0.0 equals 0.0 here)."""
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(ours, f), getattr(ref, f), err_msg=f"{f} {what}")


def reference_step(bt: Battle, kind, direction, target, ticks: int) -> None:
    orders = _RefOrders(bt, kind, direction, target)
    for _ in range(ticks):
        _tick(bt, orders)


class _RefOrders:
    """What stays fixed over the ticks of one step: the orders and the units' types."""

    def __init__(self, bt: Battle, kind, direction, target) -> None:
        B, n = bt.hp.shape
        ut = bt.utype
        self.rows = np.arange(B)[:, None]
        self.tgt = tgt = np.clip(target, 0, n - 1)
        t_ut = ut[self.rows, tgt]
        self.wants = ((kind == ATTACK) | (kind == HEAL)) & (tgt != np.arange(n)[None])
        self.attack, self.heal = kind == ATTACK, kind == HEAL
        self.reach = REACH[ut] + RADIUS[ut] + RADIUS[t_ut]
        self.move = DIRECTIONS[np.clip(direction, 0, 3)] * (kind == MOVE)[..., None]
        self.step_len = speed(ut, bt.team) * DT
        self.full = max_hp(ut, bt.team)
        self.cooldown = COOLDOWN[ut]
        self.suicide = SUICIDE[ut]
        self.splash = RADIUS_SPLASH[ut] | LINE_SPLASH[ut]
        bonus = BONUS[ut] * ((BONUS_LIGHT[ut] & LIGHT[t_ut]) | (BONUS_ARMORED[ut] & ARMORED[t_ut]))
        self.target_damage = HITS[ut] * (DAMAGE[ut] + bonus)  # raw damage of one attack on the target
        self.hits = HITS[ut]
        self.flat_tgt = (self.rows * n + tgt).ravel()
        self.radius = RADIUS[ut]
        self.overlap = self.radius[:, :, None] + self.radius[:, None, :]
        self.ground = ~AIR[ut]
        self.offdiag = ~np.eye(n, dtype=bool)
        self.tie = np.sign(np.arange(n)[None, :] - np.arange(n)[:, None]) * 1e-3


def _tick(bt: Battle, o: _RefOrders) -> None:
    alive = bt.alive
    to = bt.pos[o.rows, o.tgt] - bt.pos  # [B, U, 2]
    t_dist = np.sqrt(to[..., 0] ** 2 + to[..., 1] ** 2)
    bt.cooldown = np.maximum(bt.cooldown - DT, 0.0)
    acting = alive & o.wants & alive[o.rows, o.tgt]
    in_reach = t_dist <= o.reach
    fire = acting & in_reach & o.attack & (bt.cooldown <= 0.0)
    heal = acting & in_reach & o.heal
    # Movement: a move order, or walking to an out-of-reach target.
    walk = acting & ~in_reach
    heading = np.where(walk[..., None], to / np.maximum(t_dist, 1e-9)[..., None], o.move)
    bt.pos = bt.pos + heading * (o.step_len * alive)[..., None]

    if fire.any():
        _apply_damage(bt, fire, o)
        _death_bursts(bt, alive & ~fire & o.suicide, o)
    heal &= bt.alive & bt.alive[o.rows, o.tgt]  # the dead stay dead
    if heal.any():
        _apply_heal(bt, heal, o)
    bt.cooldown = np.where(fire, o.cooldown, bt.cooldown)
    bt.hp = np.where(fire & o.suicide, 0.0, bt.hp)
    _regenerate(bt, o)
    _push_apart(bt, o)


def _death_bursts(bt: Battle, candidates: NDArray[np.bool_], o: _RefOrders) -> None:
    """Killed banelings burst, pass by pass, on live ground opponents within their splash radius."""
    burst_done = np.zeros_like(candidates)
    while True:
        burst = candidates & ~burst_done & (bt.hp <= 0)
        if not burst.any():
            return
        burst_done |= burst
        B, n = bt.hp.shape
        raw, hits = np.zeros((B, n)), np.zeros((B, n))
        for b, i in zip(*np.nonzero(burst)):
            att, vic = bt.utype[b, i], bt.utype[b]
            near = np.linalg.norm(bt.pos[b] - bt.pos[b, i], axis=-1) <= SPLASH_SIZE[att]
            victims = (bt.team != bt.team[i]) & (bt.hp[b] > 0) & ~AIR[vic] & near
            bonus = BONUS[att] * ((BONUS_LIGHT[att] & LIGHT[vic]) | (BONUS_ARMORED[att] & ARMORED[vic]))
            raw[b] += victims * HITS[att] * (DAMAGE[att] + bonus)
            hits[b] += victims * HITS[att]
        _land(bt, raw, hits)


def ref_splash_victims(bt: Battle, b: NDArray[np.int64], i: NDArray[np.int64], tgt: NDArray[np.int64]) -> NDArray:
    """``[K, U]`` the units hit by the shots of K splashing attackers ``(b[k], i[k])`` on ``tgt[k]``."""
    K = len(b)
    ut_att, ut_vic = bt.utype[b, i], bt.utype[b]  # [K], [K, U]
    pos, p_att, p_tgt = bt.pos[b], bt.pos[b, i], bt.pos[b, tgt]  # [K, U, 2], [K, 2], [K, 2]
    same_side = (bt.team[None, :] == bt.team[tgt][:, None]) & bt.alive[b] & ~AIR[ut_vic]
    size, r = SPLASH_SIZE[ut_att][:, None], RADIUS[ut_vic]
    # Baneling: everything on the target's side within the splash radius of the baneling.
    radial = RADIUS_SPLASH[ut_att][:, None] & (np.linalg.norm(pos - p_att[:, None], axis=-1) <= size)
    # Colossus: a line across the shot at the target, 2 * 1.4 wide and 2 * 0.15 deep.
    shot = p_tgt - p_att
    shot = shot / np.maximum(np.linalg.norm(shot, axis=-1, keepdims=True), 1e-9)
    v = pos - p_tgt[:, None]  # victim - target point
    along = np.abs(v[..., 0] * shot[:, None, 0] + v[..., 1] * shot[:, None, 1])
    across = np.abs(v[..., 0] * shot[:, None, 1] - v[..., 1] * shot[:, None, 0])
    line = LINE_SPLASH[ut_att][:, None] & (along <= LINE_DEPTH + r) & (across <= size + r)
    hit = (radial | line) & same_side
    hit[np.arange(K), tgt] = True
    return hit


def _apply_damage(bt: Battle, fire: NDArray[np.bool_], o: _RefOrders) -> None:
    ut = bt.utype
    B, n = bt.hp.shape
    single = fire & ~o.splash  # single-target shots: scattered onto the targets
    raw = np.bincount(o.flat_tgt, weights=(o.target_damage * single).ravel(), minlength=B * n).reshape(B, n)
    hits = np.bincount(o.flat_tgt, weights=(o.hits * single).ravel(), minlength=B * n).reshape(B, n)
    b, i = np.nonzero(fire & o.splash)
    if len(b):
        victims = ref_splash_victims(bt, b, i, o.tgt[b, i])
        att, vic = ut[b, i][:, None], ut[b]
        bonus = BONUS[att] * ((BONUS_LIGHT[att] & LIGHT[vic]) | (BONUS_ARMORED[att] & ARMORED[vic]))
        np.add.at(raw, b, victims * HITS[att] * (DAMAGE[att] + bonus))
        np.add.at(hits, b, victims * HITS[att])
    _land(bt, raw, hits)


def _land(bt: Battle, raw: NDArray[np.float64], hits: NDArray[np.float64]) -> None:
    ut = bt.utype
    absorbed = np.minimum(bt.shield, raw)
    rest = raw - absorbed
    hp_hits = np.where(raw > 0, np.ceil(hits * rest / np.maximum(raw, 1e-9) - 1e-9), 0.0)  # hits reaching hp
    hp_loss = np.where(rest > 0, np.maximum(rest - ARMOR[ut] * hp_hits, U.MIN_DAMAGE * hp_hits), 0.0)
    bt.shield = bt.shield - absorbed
    bt.hp = np.maximum(bt.hp - hp_loss, 0.0)
    bt.since_damage = np.where(raw > 0, 0.0, bt.since_damage)


def _apply_heal(bt: Battle, heal: NDArray[np.bool_], o: _RefOrders) -> None:
    tgt = o.tgt
    B, n = bt.hp.shape
    amount = np.where(heal, np.minimum(DAMAGE[bt.utype] * DT, bt.energy * U.HEAL_PER_ENERGY), 0.0)
    flat = (np.arange(B)[:, None] * n + tgt).ravel()
    received = np.bincount(flat, weights=amount.ravel(), minlength=B * n).reshape(B, n)
    missing = o.full - bt.hp
    scale = np.where(received > 0, np.minimum(1.0, missing / np.maximum(received, 1e-9)), 0.0)
    bt.hp = bt.hp + received * scale
    used = amount * scale[np.arange(B)[:, None], tgt]
    bt.energy = bt.energy - used / U.HEAL_PER_ENERGY


def _regenerate(bt: Battle, o: _RefOrders) -> None:
    alive, ut = bt.alive, bt.utype
    bt.since_damage = bt.since_damage + DT
    regen = alive & (bt.since_damage >= U.SHIELD_REGEN_DELAY)
    bt.shield = np.where(regen, np.minimum(bt.shield + U.SHIELD_REGEN * DT, SHIELD[ut]), bt.shield)
    bt.hp = np.where(alive & (REGEN[ut] > 0), np.minimum(bt.hp + REGEN[ut] * DT, o.full), bt.hp)
    bt.energy = np.where(
        alive & HEALS[ut], np.minimum(bt.energy + U.MEDIVAC_ENERGY_REGEN * DT, U.MEDIVAC_ENERGY_MAX), 0.0
    )


def _push_apart(bt: Battle, o: _RefOrders) -> None:
    ground = bt.alive & o.ground
    dx, dy = bt.offsets()
    dist = np.sqrt(dx * dx + dy * dy)
    pair = ground[:, :, None] & ground[:, None, :] & o.offdiag & (dist < o.overlap)
    if pair.any():
        # Exactly coincident units separate along a fixed per-pair direction (+-x by index).
        same = dist < 1e-3
        if same.any():
            dx = np.where(same, o.tie, dx)
            dy = np.where(same, 0.0, dy)
            dist = np.where(same, 1e-3, dist)
        push = np.where(pair, o.overlap / dist - 1.0, 0.0)
        bt.pos = bt.pos - 0.5 * np.stack([(dx * push).sum(2), (dy * push).sum(2)], -1)
    r = o.radius[..., None]
    bt.pos = np.minimum(np.maximum(bt.pos, r), MAP_SIZE - r)


def random_battle(rng: np.random.Generator, B: int, n: int, m: int, spread: float) -> Battle:
    bt = Battle.empty(B, n, m)
    for b in range(B):
        types = rng.integers(0, 9, n + m)
        centre = rng.uniform(8, 24, 2)
        bt.place(b, types, centre + rng.uniform(-spread, spread, (n + m, 2)))
    return bt


def random_orders(rng: np.random.Generator, B: int, u: int):
    kind = rng.integers(0, 4, (B, u))
    return kind, rng.integers(0, 4, (B, u)), rng.integers(0, u, (B, u))


@pytest.mark.parametrize("seed", range(6))
def test_kernel_matches_the_reference_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    B, n, m = int(rng.integers(1, 9)), int(rng.integers(2, 8)), int(rng.integers(1, 8))
    ours = random_battle(rng, B, n, m, spread=float(rng.choice([1.0, 3.0, 8.0])))
    ours.since_damage[:] = rng.choice([0.0, 9.5], ours.hp.shape)  # some shields about to regenerate
    ref = copy.deepcopy(ours)
    for step in range(40):
        orders = random_orders(rng, B, n + m)
        if step % 5 == 0:  # coincident units separate along the tie-break direction
            ours.pos[:, 1] = ours.pos[:, 0]
            ref.pos[:, 1] = ref.pos[:, 0]
        ticks = int(rng.choice([1, 8]))
        sim.step(ours, *orders, ticks=ticks)
        reference_step(ref, *orders, ticks=ticks)
        assert_same_values(ours, ref, f"after step {step}")


def test_kernel_rereads_state_changed_between_steps():
    rng = np.random.default_rng(7)
    ours = random_battle(rng, 3, 4, 4, spread=2.0)
    ref = copy.deepcopy(ours)
    for step in range(20):
        orders = random_orders(rng, 3, 8)
        sim.step(ours, *orders)
        reference_step(ref, *orders, ticks=sim.TICKS_PER_STEP)
        for bt in (ours, ref):  # an outside edit: a kill, a revival, a new episode's types
            bt.hp[step % 3, step % 8] = 0.0 if step % 2 else 40.0
        if step == 10:
            for bt in (ours, ref):
                bt.place(1, np.full(8, U.ZEALOT.index), np.full((8, 2), 16.0) + np.arange(8)[:, None] * 0.1)
        assert_same_values(ours, ref, f"after step {step}")


def test_kernel_matches_the_reference_on_a_large_batch():
    """Large batches take the other pairwise-difference path."""
    rng = np.random.default_rng(11)
    ours = random_battle(rng, 60, 10, 10, spread=3.0)
    ref = copy.deepcopy(ours)
    for step in range(6):
        orders = random_orders(rng, 60, 20)
        sim.step(ours, *orders)
        reference_step(ref, *orders, ticks=sim.TICKS_PER_STEP)
        assert_same_values(ours, ref, f"after step {step}")


def bits(a: NDArray) -> NDArray:
    """The raw bits of an array, so that comparisons tell -0.0 from 0.0 and NaNs apart."""
    a = np.ascontiguousarray(a)
    return a.view(np.uint8 if a.dtype.itemsize == 1 else f"u{a.dtype.itemsize}")


def assert_same_bits(ours: Battle, ref: Battle, what: str) -> None:
    for f in FIELDS:
        np.testing.assert_array_equal(bits(getattr(ours, f)), bits(getattr(ref, f)), err_msg=f"{f} {what}")


@pytest.mark.parametrize("seed", range(40))
def test_compiled_kernel_matches_the_numpy_kernel_bit_for_bit(seed):
    """Random battles of every type (teams of up to 12 + 12), random orders, 1 to 8 ticks a step."""
    rng = np.random.default_rng(100 + seed)
    B, n, m = int(rng.integers(1, 9)), int(rng.integers(2, 13)), int(rng.integers(1, 13))
    ours = random_battle(rng, B, n, m, spread=float(rng.choice([0.5, 1.0, 3.0, 8.0])))
    ours.since_damage[:] = rng.choice([0.0, 9.5], ours.hp.shape)
    ref = copy.deepcopy(ours)
    for step in range(30):
        orders = random_orders(rng, B, n + m)
        if step % 7 == 0:  # coincident units
            for bt in (ours, ref):
                bt.pos[:, -1] = bt.pos[:, 0]
        ticks = int(rng.choice([1, 3, 8]))
        dt = DT if seed % 4 else 1 / 16  # the default clock, and the first release's
        sim.step(ours, *orders, ticks=ticks, dt=dt)
        sim_reference.step(ref, *orders, ticks=ticks, dt=dt)
        assert_same_bits(ours, ref, f"after step {step}")


def test_compiled_kernel_matches_the_numpy_kernel_on_large_teams():
    """Rows of 8 or more units take numpy's pairwise summation in push-apart; 60 battles of 12 + 12."""
    rng = np.random.default_rng(5)
    ours = random_battle(rng, 60, 12, 12, spread=2.0)
    ref = copy.deepcopy(ours)
    for step in range(8):
        orders = random_orders(rng, 60, 24)
        sim.step(ours, *orders)
        sim_reference.step(ref, *orders, ticks=sim.TICKS_PER_STEP)
        assert_same_bits(ours, ref, f"after step {step}")


def test_np_sum_is_numpys_summation():
    rng = np.random.default_rng(3)
    for n in [*range(1, 40), 127, 128, 129, 300]:
        for _ in range(20):
            x = rng.normal(size=n) * 10 ** rng.uniform(-6, 6, n)
            assert bits(np.array(_kernel._np_sum(x, n))) == bits(np.array(x.sum())), n


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_compiled_env_matches_the_numpy_env_bit_for_bit(scenario):
    """Whole episodes: scripted AI, kernel, reward, terminations, observations, state, masks.

    Every enemy AI, SMACv2's observation quirk on and off, both clocks.
    """
    B, steps = 4, 120
    k = list(SCENARIOS).index(scenario)
    options = {
        "difficulty": ("smacv2", "easy", "normal", "hard")[k % 4],
        "smacv2_observation_quirk": k % 3 != 1,
        "step_seconds": 0.5 if k % 5 == 4 else sim.STEP_SECONDS,
    }
    for distribution in ("train", "test"):
        ours = ContextualBatch(SkirmishTask(B, scenario=scenario, **options), context_distribution=distribution)
        ref = ContextualBatch(NumpySkirmishTask(B, scenario=scenario, **options), context_distribution=distribution)
        for e in (ours, ref):
            e.reset(np.arange(B), seeds=[10 * k + b for b in range(B)])
        rng = np.random.default_rng(k)
        for t in range(steps):
            mask = ours.action_masks()
            for name in ("action_masks", "observations", "state"):
                a, b = getattr(ours, name)(), getattr(ref, name)()
                assert a.dtype == b.dtype and a.shape == b.shape, name
                np.testing.assert_array_equal(bits(a), bits(b), err_msg=f"{name} at step {t} ({distribution})")
            actions = (rng.random(mask.shape) * mask).argmax(-1)
            ours.step(actions)
            ref.step(actions)
            for name in ("reward", "terminated", "truncated"):
                np.testing.assert_array_equal(bits(getattr(ours, name)), bits(getattr(ref, name)), err_msg=name)
            assert_same_bits(ours.task.battle, ref.task.battle, f"at step {t} ({distribution})")
            for name in ("held", "spotter", "cut"):
                np.testing.assert_array_equal(getattr(ours.task, name), getattr(ref.task, name), err_msg=name)
            done = np.flatnonzero(ours.done)
            if done.size:
                ours.reset(done)
                ref.reset(done)


def test_compiled_getters_follow_outside_edits():
    """The getters are computed once per state; an edit of the battle or of the last actions is seen."""
    ours, ref = SkirmishTask(2, scenario="terran_5_vs_5"), NumpySkirmishTask(2, scenario="terran_5_vs_5")
    for e in (ContextualBatch(ours), ContextualBatch(ref)):
        e.reset(np.arange(2), seeds=[0, 1])
    ours.observations()
    for task in (ours, ref):
        task.battle.hp[0, 0] = 0.0
        task.battle.pos[1, 3] = [5.0, 5.0]
        task.last_actions[1, 2] = 1
    for name in ("observations", "state", "action_mask"):
        np.testing.assert_array_equal(bits(getattr(ours, name)()), bits(getattr(ref, name)()), err_msg=name)
