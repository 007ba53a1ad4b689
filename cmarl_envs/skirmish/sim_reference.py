"""The numpy combat kernel, kept as the reference that :func:`cmarl_envs.skirmish.sim.step` must match.

This is the pure-numpy kernel the family shipped with before the hot paths were compiled
(:mod:`cmarl_envs.skirmish._kernel`): B battles as ``[B, U]`` arrays, a few dozen numpy
calls per tick, with per-episode and per-step lookups cached, and the mechanics issue 16
added (heals only on the living, baneling death bursts, Zerg regeneration, the agents'
copies' health and speed, the clock as a parameter). ``tests/cmarl_envs/skirmish/test_kernel.py``
checks that the compiled kernel agrees with it bit for bit on random battles.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.skirmish import units as U
from cmarl_envs.skirmish.scenarios import MAP_SIZE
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
    LINE_SPLASH,
    MOVE,
    RADIUS,
    RADIUS_SPLASH,
    REACH,
    REGEN,
    SHIELD,
    SPLASH_SIZE,
    SUICIDE,
    TICKS_PER_STEP,
    Battle,
    max_hp,
    speed,
    splash_victims,
)


def step(
    battle: Battle,
    kind: NDArray[np.int64],
    direction: NDArray[np.int64],
    target: NDArray[np.int64],
    ticks: int = TICKS_PER_STEP,
    dt: float = DT,
) -> Battle:
    """Advance every battle ``ticks`` ticks under fixed orders; updates ``battle`` in place.

    :param kind: ``[B, U]`` order: :data:`STOP`, :data:`MOVE`, :data:`ATTACK` or :data:`HEAL`.
    :param direction: ``[B, U]`` move direction, an index into :data:`DIRECTIONS`.
    :param target: ``[B, U]`` the unit index attacked or healed.
    :param dt: seconds per tick.
    :return: ``battle``.
    """
    _own_arrays(battle)
    orders = _Orders(battle, kind, direction, target, dt)
    # Shields regenerate only some seconds after the last damage: skip the test while nobody is near it.
    orders.regen = float(battle.since_damage.max()) + (ticks + 1) * dt >= U.SHIELD_REGEN_DELAY
    if not orders.has_heals:
        battle.energy.fill(0.0)  # what _regenerate would write for every unit
    for _ in range(ticks):
        _tick(battle, orders)
    return battle


def _own_arrays(bt: Battle) -> None:
    """Make the state arrays writable float64 arrays of their own, so ticks can update them in place."""
    for name in ("pos", "hp", "shield", "cooldown", "energy", "since_damage"):
        a = getattr(bt, name)
        if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable):
            setattr(bt, name, np.array(a, np.float64))


class _Types:
    """Lookups that depend on the unit types only, kept until the types change (a new episode)."""

    def __init__(self, bt: Battle, dt: float) -> None:
        B, n = bt.hp.shape
        ut = bt.utype
        self.key = (ut.tobytes(), bt.team.tobytes(), dt)
        self.shape = ut.shape
        self.rows = np.arange(B)[:, None]
        self.row_base = self.rows * n
        self.arange = np.arange(n)[None]
        self.own_reach = REACH[ut] + RADIUS[ut]
        self.step_len = speed(ut, bt.team) * dt
        self.dt = dt
        self.full = max_hp(ut, bt.team)
        self.regen_rate = REGEN[ut]
        self.any_regen = bool((self.regen_rate > 0).any())
        self.heal_step = DAMAGE[ut] * dt
        self.cooldown = COOLDOWN[ut]
        self.suicide = SUICIDE[ut]
        self.any_suicide = bool(self.suicide.any())
        self.splash = RADIUS_SPLASH[ut] | LINE_SPLASH[ut]
        self.any_splash = bool(self.splash.any())
        self.not_splash = ~self.splash
        self.hits = HITS[ut]
        self.radius = RADIUS[ut]
        self.lo = self.radius[..., None]
        self.hi = MAP_SIZE - self.lo
        self.overlap = self.radius[:, :, None] + self.radius[:, None, :]
        self.ground = ~AIR[ut]
        self.offdiag = ~np.eye(n, dtype=bool)
        self.tie = np.sign(np.arange(n)[None, :] - np.arange(n)[:, None]) * 1e-3
        self.diff = _diff_matrix(n) if B * n**3 <= 150_000 else None
        self.armor = ARMOR[ut]
        self.max_shield = SHIELD[ut]
        self.heals = HEALS[ut]
        self.has_heals = bool(self.heals.any())
        self.bonus = BONUS[ut]
        self.bonus_light = BONUS_LIGHT[ut]
        self.bonus_armored = BONUS_ARMORED[ut]
        self.damage = DAMAGE[ut]


def _diff_matrix(n: int) -> NDArray[np.float64]:
    """``[2n, 2n * n]``: flat ``(x0, y0, x1, y1, ...) @ D`` is ``(dx, dy)`` with ``dx[i, j] = x_j - x_i``."""
    D = np.zeros((2 * n, 2, n, n))
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    for c in range(2):
        np.add.at(D, (2 * j + c, c, i, j), 1.0)
        np.add.at(D, (2 * i + c, c, i, j), -1.0)
    return D.reshape(2 * n, 2 * n * n)


def _norm(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.linalg.norm(v, axis=-1)`` of 2-vectors (the same sum, so the same bits), with less overhead."""
    sq = v * v
    return np.sqrt(sq[..., 0] + sq[..., 1])


def _any(a: NDArray[np.bool_]) -> bool:
    """``a.any()`` with less call overhead."""
    return np.count_nonzero(a) > 0


def _types(bt: Battle, dt: float) -> _Types:
    """The cached :class:`_Types` of ``bt``, rebuilt when its types or the clock changed."""
    c = getattr(bt, "_types_cache", None)
    if c is None or c.shape != bt.utype.shape or c.key != (bt.utype.tobytes(), bt.team.tobytes(), dt):
        c = _Types(bt, dt)
        bt._types_cache = c  # type: ignore[attr-defined]
    return c


class _Orders:
    """What stays fixed over the ticks of one step: the orders and the units' types.

    Also what changes only when a unit dies (:meth:`refresh`): who is alive, who acts.
    """

    def __init__(self, bt: Battle, kind, direction, target, dt: float) -> None:
        B, n = bt.hp.shape
        c = _types(bt, dt)
        self.types = c
        ut = bt.utype
        self.rows = c.rows
        self.tgt = tgt = np.minimum(np.maximum(target, 0), n - 1)
        self.flat_tgt = (c.row_base + tgt).ravel()
        t_ut = ut.ravel()[self.flat_tgt].reshape(B, n)
        self.attack, self.heal = kind == ATTACK, kind == HEAL
        self.wants = (self.attack | self.heal) & (tgt != c.arange)
        self.reach = c.own_reach + RADIUS[t_ut]
        self.move = DIRECTIONS[np.minimum(np.maximum(direction, 0), 3)] * (kind == MOVE)[..., None]
        self.any_move = bool((kind == MOVE).any())
        self.step_len = c.step_len
        self.cooldown = c.cooldown
        self.suicide = c.suicide
        self.any_suicide = c.any_suicide
        self.splash = c.splash
        self.any_splash = c.any_splash
        bonus = c.bonus * ((c.bonus_light & LIGHT[t_ut]) | (c.bonus_armored & ARMORED[t_ut]))
        self.target_damage = c.hits * (c.damage + bonus)  # raw damage of one attack on the target
        self.hits = c.hits
        if c.any_splash:
            self.single_damage = self.target_damage * c.not_splash
            self.single_hits = c.hits * c.not_splash
        else:
            self.single_damage, self.single_hits = self.target_damage, c.hits
        self.radius = c.radius
        self.lo, self.hi = c.lo, c.hi
        self.overlap = c.overlap
        self.ground = c.ground
        self.offdiag = c.offdiag
        self.tie = c.tie
        self.diff = c.diff
        self.armor = c.armor
        self.max_shield = c.max_shield
        self.heals = c.heals
        self.has_heals = c.has_heals
        self.size = B * n
        self.regen = True
        self.refresh(bt)

    def refresh(self, bt: Battle, alive: NDArray[np.bool_] | None = None) -> None:
        """Recompute what depends on who is alive (after a unit died)."""
        self.alive = alive = bt.hp > 0 if alive is None else alive
        self.n_alive = np.count_nonzero(alive)
        acting = alive & self.wants & alive.ravel()[self.flat_tgt].reshape(alive.shape)
        self.fire_ready = acting & self.attack
        self.heal_ready = acting & self.heal
        self.any_heal = _any(self.heal_ready)
        self.acting = acting
        self.any_acting = _any(acting)
        self.moving = (self.step_len * alive)[..., None]
        ground = alive & self.ground
        self.pairs = ground[:, :, None] & ground[:, None, :] & self.offdiag
        self.any_pairs = _any(self.pairs)
        self.energy_units = alive & self.heals


def _tick(bt: Battle, o: _Orders) -> None:
    pos = bt.pos
    if o.any_acting:
        to = pos.reshape(-1, 2)[o.flat_tgt].reshape(pos.shape)
        to -= pos  # [B, U, 2]
        sq = to * to
        t_dist = np.sqrt(sq[..., 0] + sq[..., 1])
        in_reach = t_dist <= o.reach
    cd = bt.cooldown
    np.subtract(cd, o.types.dt, out=cd)
    np.maximum(cd, 0.0, out=cd)
    if o.any_acting:
        fire = o.fire_ready & in_reach
        fire &= cd <= 0.0
        any_fire = _any(fire)
        # Movement: a move order, or walking to an out-of-reach target.
        walk = np.greater(o.acting, in_reach)  # acting & ~in_reach
        if _any(walk):
            heading = np.where(walk[..., None], to / np.maximum(t_dist, 1e-9)[..., None], o.move)
            pos += heading * o.moving
        elif o.any_move:
            pos += o.move * o.moving
    else:
        any_fire = False
        if o.any_move:
            pos += o.move * o.moving

    if any_fire:
        alive_before = o.alive
        _apply_damage(bt, fire, o)
        if o.any_suicide:
            _death_bursts(bt, alive_before, fire, o)
    if o.any_heal:
        heal = o.heal_ready & in_reach
        if any_fire:  # a heal needs a healer and a patient alive after this tick's damage: the dead stay dead
            hp_now = bt.hp > 0
            heal &= hp_now
            heal &= hp_now.ravel()[o.flat_tgt].reshape(hp_now.shape)
        if _any(heal):
            _apply_heal(bt, heal, o.tgt, o.types)
    if any_fire:
        np.copyto(bt.cooldown, o.cooldown, where=fire)
        if o.any_suicide:
            np.copyto(bt.hp, 0.0, where=fire & o.suicide)
        alive = bt.hp > 0
        if np.count_nonzero(alive) != o.n_alive:  # someone died (the dead never come back)
            o.refresh(bt, alive)
    _regenerate(bt, o)
    _push_apart(bt, o)


def _apply_damage(bt: Battle, fire: NDArray[np.bool_], o: _Orders) -> None:
    ut = bt.utype
    B, n = bt.hp.shape
    # single-target shots: scattered onto the targets
    idx, w_raw, w_hits = o.flat_tgt, (o.single_damage * fire).ravel(), (o.single_hits * fire).ravel()
    if o.any_splash:
        b, i = np.nonzero(fire & o.splash)
        if len(b):
            victims = splash_victims(bt, b, i, o.tgt[b, i])
            att, vic = ut[b, i][:, None], ut[b]
            bonus = BONUS[att] * ((BONUS_LIGHT[att] & LIGHT[vic]) | (BONUS_ARMORED[att] & ARMORED[vic]))
            # Splash after the single shots, in attacker order: one bincount sums as np.add.at would.
            idx = np.concatenate((idx, (b[:, None] * n + np.arange(n)).ravel()))
            w_raw = np.concatenate((w_raw, (victims * HITS[att] * (DAMAGE[att] + bonus)).ravel()))
            w_hits = np.concatenate((w_hits, (victims * HITS[att]).ravel()))
    raw = np.bincount(idx, weights=w_raw, minlength=o.size).reshape(B, n)
    hits = np.bincount(idx, weights=w_hits, minlength=o.size).reshape(B, n)
    _apply_raw(bt, raw, hits, o.armor)


def _apply_raw(bt: Battle, raw: NDArray[np.float64], hits: NDArray[np.float64], armor: NDArray[np.float64]) -> None:
    """``[B, U]`` raw damage and hits onto shields, then hit points less armor per hit (at least the minimum)."""
    absorbed = np.minimum(bt.shield, raw)
    rest = raw - absorbed
    # Hits reaching hp. Where nothing reaches them (raw or rest 0) this is -0 and so is the loss:
    # hp - (+-0) is hp, as with the 0 the masked form would give.
    hp_hits = np.ceil(hits * rest / np.maximum(raw, 1e-9) - 1e-9)
    hp_loss = np.maximum(rest - armor * hp_hits, U.MIN_DAMAGE * hp_hits)
    bt.shield -= absorbed
    hp = bt.hp
    hp -= hp_loss
    np.maximum(hp, 0.0, out=hp)
    np.copyto(bt.since_damage, 0.0, where=raw > 0)


def _death_bursts(bt: Battle, alive_before: NDArray[np.bool_], fire: NDArray[np.bool_], o: _Orders) -> None:
    """Banelings killed this tick (not by their own attack) burst where they die, as in SC2.

    Pass by pass: the banelings that died and have not burst yet hit every live ground
    opponent within their splash radius; banelings those bursts kill burst in the next pass.
    """
    B, n = bt.hp.shape
    ut = bt.utype
    candidates = alive_before & ~fire & o.suicide
    done = np.zeros_like(candidates)
    while True:
        burst = candidates & ~done & ~(bt.hp > 0)
        if not _any(burst):
            return
        done |= burst
        b, i = np.nonzero(burst)
        att, vic = ut[b, i][:, None], ut[b]  # [K, 1], [K, U]
        victims = (bt.team[None, :] != bt.team[i][:, None]) & (bt.hp[b] > 0) & ~AIR[vic]
        victims &= _norm(bt.pos[b] - bt.pos[b, i][:, None]) <= SPLASH_SIZE[att]
        bonus = BONUS[att] * ((BONUS_LIGHT[att] & LIGHT[vic]) | (BONUS_ARMORED[att] & ARMORED[vic]))
        idx = (b[:, None] * n + np.arange(n)).ravel()
        raw = np.bincount(idx, weights=(victims * HITS[att] * (DAMAGE[att] + bonus)).ravel(), minlength=B * n)
        hits = np.bincount(idx, weights=(victims * HITS[att]).ravel(), minlength=B * n)
        _apply_raw(bt, raw.reshape(B, n), hits.reshape(B, n), o.armor)


def _apply_heal(bt: Battle, heal: NDArray[np.bool_], tgt: NDArray[np.int64], c: _Types) -> None:
    if not heal.any():
        return
    B, n = bt.hp.shape
    amount = np.where(heal, np.minimum(c.heal_step, bt.energy * U.HEAL_PER_ENERGY), 0.0)
    flat = (np.arange(B)[:, None] * n + tgt).ravel()
    received = np.bincount(flat, weights=amount.ravel(), minlength=B * n).reshape(B, n)
    missing = c.full - bt.hp
    scale = np.where(received > 0, np.minimum(1.0, missing / np.maximum(received, 1e-9)), 0.0)
    bt.hp = bt.hp + received * scale
    used = amount * scale[np.arange(B)[:, None], tgt]
    bt.energy = bt.energy - used / U.HEAL_PER_ENERGY


def _regenerate(bt: Battle, o: _Orders) -> None:
    dt = o.types.dt
    sd = bt.since_damage
    sd += dt
    if o.regen:
        regen = o.alive & (sd >= U.SHIELD_REGEN_DELAY)
        if _any(regen):
            np.copyto(bt.shield, np.minimum(bt.shield + U.SHIELD_REGEN * dt, o.max_shield), where=regen)
    if o.types.any_regen:
        grow = o.alive & (o.types.regen_rate > 0)
        if _any(grow):
            np.copyto(bt.hp, np.minimum(bt.hp + o.types.regen_rate * dt, o.types.full), where=grow)
    if o.has_heals:
        bt.energy = np.where(
            o.energy_units, np.minimum(bt.energy + U.MEDIVAC_ENERGY_REGEN * dt, U.MEDIVAC_ENERGY_MAX), 0.0
        )


def _push_apart(bt: Battle, o: _Orders) -> None:
    pos = bt.pos
    if o.any_pairs:
        B, n = o.alive.shape
        # [B, 2, U, U]: (dx, dy) with d[b, :, i, j] = pos_j - pos_i, as one product (exact: +-1 entries).
        if o.diff is not None:
            d = (pos.reshape(B, 2 * n) @ o.diff).reshape(B, 2, n, n)
        else:  # large batches: the product stops paying (BLAS goes slow there)
            xy = pos.transpose(0, 2, 1).copy()  # [B, 2, U]
            d = xy[:, :, None, :] - xy[:, :, :, None]
        sq = d * d
        dist = np.sqrt(sq[:, 0] + sq[:, 1])
        pair = dist < o.overlap
        pair &= o.pairs
        if _any(pair):
            # Exactly coincident units separate along a fixed per-pair direction (+-x by index).
            close = dist < 1e-3
            close &= pair
            if _any(close):
                same = dist < 1e-3
                d[:, 0] = np.where(same, o.tie, d[:, 0])
                d[:, 1] = np.where(same, 0.0, d[:, 1])
            np.maximum(dist, 1e-3, out=dist)
            push = np.divide(o.overlap, dist, out=dist)
            push -= 1.0
            push *= pair
            d *= push[:, None]
            shift = d.sum(3)
            shift *= 0.5
            pos -= shift.transpose(0, 2, 1)
    np.maximum(pos, o.lo, out=pos)
    np.minimum(pos, o.hi, out=pos)
