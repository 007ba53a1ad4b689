"""The combat kernel: B battles stepped as ``[B, U]`` arrays, no loop over units or battles.

Units ``0 .. n_allies - 1`` are the allies (team 0), the rest the enemies (team 1). One
env step is :data:`TICKS_PER_STEP` ticks of :data:`DT` seconds. Each tick, every alive unit
follows its order (stop, move in a cardinal direction, attack or heal a unit): an attacker
out of reach walks to its target, in reach it fires when its cooldown is over. Damage is
summed over attackers (focus fire stacks), shields absorb it first, armor reduces each hit
that reaches hit points. Then ground units are pushed apart and clamped to the map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.skirmish import units as U
from cmarl_envs.skirmish.scenarios import MAP_SIZE

DT = 1 / 16  # seconds per tick
TICKS_PER_STEP = 8
STOP, MOVE, ATTACK, HEAL = 0, 1, 2, 3
#: unit vectors of moves north, south, east, west.
DIRECTIONS = np.array([[0.0, 1.0], [0.0, -1.0], [1.0, 0.0], [-1.0, 0.0]])

HP = U.type_table("hp")
SHIELD = U.type_table("shield")
ARMOR = U.type_table("armor")
DAMAGE = U.type_table("damage")
HITS = U.type_table("hits")
BONUS = U.type_table("bonus")
BONUS_LIGHT = np.array([u.bonus_vs == "light" for u in U.UNIT_TYPES])
BONUS_ARMORED = np.array([u.bonus_vs == "armored" for u in U.UNIT_TYPES])
LIGHT = U.type_table("light").astype(bool)
ARMORED = U.type_table("armored").astype(bool)
AIR = U.type_table("air").astype(bool)
HITS_AIR = U.type_table("hits_air").astype(bool)
HEALS = U.type_table("heals").astype(bool)
LINE_SPLASH = np.array([u.splash == "line" for u in U.UNIT_TYPES])
RADIUS_SPLASH = np.array([u.splash == "radius" for u in U.UNIT_TYPES])
SPLASH_SIZE = U.type_table("splash_size")
SUICIDE = U.type_table("suicide").astype(bool)
COOLDOWN = U.type_table("cooldown")
REACH = U.type_table("attack_range")
SHOOT_RANGE = np.array([u.shoot_range for u in U.UNIT_TYPES])
SIGHT = U.type_table("sight")
SPEED = U.type_table("speed")
RADIUS = U.type_table("radius")
COOLDOWN_NORM = U.type_table("cooldown_norm")
LINE_DEPTH = 0.15  # half-depth of the colossus's line splash


@dataclass
class Battle:
    """B battles of ``U`` units; every array is ``[B, U]`` (``pos`` is ``[B, U, 2]``).

    :param team: ``[U]`` 0 for allies, 1 for enemies.
    """

    team: NDArray[np.int64]
    utype: NDArray[np.int64]
    pos: NDArray[np.float64]
    hp: NDArray[np.float64]
    shield: NDArray[np.float64]
    cooldown: NDArray[np.float64]
    energy: NDArray[np.float64]
    since_damage: NDArray[np.float64]

    @classmethod
    def empty(cls, num_envs: int, n_allies: int, n_enemies: int) -> Battle:
        n = n_allies + n_enemies
        z = np.zeros((num_envs, n))
        team = np.r_[np.zeros(n_allies, np.int64), np.ones(n_enemies, np.int64)]
        return cls(team, np.zeros((num_envs, n), np.int64), np.zeros((num_envs, n, 2)), *(z.copy() for _ in range(5)))

    def place(self, b: int, types: NDArray[np.int64], pos: NDArray[np.float64]) -> None:
        """Put battle ``b`` in its start state: full health, shields and cooldowns ready."""
        self.utype[b] = types
        self.pos[b] = np.clip(pos, RADIUS[types, None], MAP_SIZE - RADIUS[types, None])
        self.hp[b] = HP[types]
        self.shield[b] = SHIELD[types]
        self.cooldown[b] = 0.0
        self.energy[b] = np.where(HEALS[types], U.MEDIVAC_ENERGY_START, 0.0)
        self.since_damage[b] = 0.0

    @property
    def alive(self) -> NDArray[np.bool_]:
        return self.hp > 0

    def offsets(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(dx, dy)``, each ``[B, U, U]``, with ``dx[b, i, j] = x_j - x_i``."""
        x, y = self.pos[..., 0], self.pos[..., 1]
        return x[:, None, :] - x[:, :, None], y[:, None, :] - y[:, :, None]

    def dist(self) -> NDArray[np.float64]:
        """``[B, U, U]`` centre distances."""
        dx, dy = self.offsets()
        return np.sqrt(dx * dx + dy * dy)

    def distances(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(rel [B, U, U, 2], dist [B, U, U])`` with ``rel[b, i, j] = pos_j - pos_i``."""
        dx, dy = self.offsets()
        return np.stack([dx, dy], -1), np.sqrt(dx * dx + dy * dy)


def step(
    battle: Battle,
    kind: NDArray[np.int64],
    direction: NDArray[np.int64],
    target: NDArray[np.int64],
    ticks: int = TICKS_PER_STEP,
) -> Battle:
    """Advance every battle ``ticks`` ticks under fixed orders; updates ``battle`` in place.

    :param kind: ``[B, U]`` order: :data:`STOP`, :data:`MOVE`, :data:`ATTACK` or :data:`HEAL`.
    :param direction: ``[B, U]`` move direction, an index into :data:`DIRECTIONS`.
    :param target: ``[B, U]`` the unit index attacked or healed.
    :return: ``battle``.
    """
    orders = _Orders(battle, kind, direction, target)
    for _ in range(ticks):
        _tick(battle, orders)
    return battle


class _Orders:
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
        self.step_len = SPEED[ut] * DT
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


def _tick(bt: Battle, o: _Orders) -> None:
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
    if heal.any():
        _apply_heal(bt, heal, o.tgt)
    bt.cooldown = np.where(fire, o.cooldown, bt.cooldown)
    bt.hp = np.where(fire & o.suicide, 0.0, bt.hp)
    _regenerate(bt)
    _push_apart(bt, o)


def splash_victims(bt: Battle, b: NDArray[np.int64], i: NDArray[np.int64], tgt: NDArray[np.int64]) -> NDArray:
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


def _apply_damage(bt: Battle, fire: NDArray[np.bool_], o: _Orders) -> None:
    ut = bt.utype
    B, n = bt.hp.shape
    single = fire & ~o.splash  # single-target shots: scattered onto the targets
    raw = np.bincount(o.flat_tgt, weights=(o.target_damage * single).ravel(), minlength=B * n).reshape(B, n)
    hits = np.bincount(o.flat_tgt, weights=(o.hits * single).ravel(), minlength=B * n).reshape(B, n)
    b, i = np.nonzero(fire & o.splash)
    if len(b):
        victims = splash_victims(bt, b, i, o.tgt[b, i])
        att, vic = ut[b, i][:, None], ut[b]
        bonus = BONUS[att] * ((BONUS_LIGHT[att] & LIGHT[vic]) | (BONUS_ARMORED[att] & ARMORED[vic]))
        np.add.at(raw, b, victims * HITS[att] * (DAMAGE[att] + bonus))
        np.add.at(hits, b, victims * HITS[att])
    absorbed = np.minimum(bt.shield, raw)
    rest = raw - absorbed
    hp_hits = np.where(raw > 0, np.ceil(hits * rest / np.maximum(raw, 1e-9) - 1e-9), 0.0)  # hits reaching hp
    hp_loss = np.where(rest > 0, np.maximum(rest - ARMOR[ut] * hp_hits, U.MIN_DAMAGE * hp_hits), 0.0)
    bt.shield = bt.shield - absorbed
    bt.hp = np.maximum(bt.hp - hp_loss, 0.0)
    bt.since_damage = np.where(raw > 0, 0.0, bt.since_damage)


def _apply_heal(bt: Battle, heal: NDArray[np.bool_], tgt: NDArray[np.int64]) -> None:
    if not heal.any():
        return
    B, n = bt.hp.shape
    amount = np.where(heal, np.minimum(DAMAGE[bt.utype] * DT, bt.energy * U.HEAL_PER_ENERGY), 0.0)
    flat = (np.arange(B)[:, None] * n + tgt).ravel()
    received = np.bincount(flat, weights=amount.ravel(), minlength=B * n).reshape(B, n)
    missing = HP[bt.utype] - bt.hp
    scale = np.where(received > 0, np.minimum(1.0, missing / np.maximum(received, 1e-9)), 0.0)
    bt.hp = bt.hp + received * scale
    used = amount * scale[np.arange(B)[:, None], tgt]
    bt.energy = bt.energy - used / U.HEAL_PER_ENERGY


def _regenerate(bt: Battle) -> None:
    alive, ut = bt.alive, bt.utype
    bt.since_damage = bt.since_damage + DT
    regen = alive & (bt.since_damage >= U.SHIELD_REGEN_DELAY)
    bt.shield = np.where(regen, np.minimum(bt.shield + U.SHIELD_REGEN * DT, SHIELD[ut]), bt.shield)
    bt.energy = np.where(
        alive & HEALS[ut], np.minimum(bt.energy + U.MEDIVAC_ENERGY_REGEN * DT, U.MEDIVAC_ENERGY_MAX), 0.0
    )


def _push_apart(bt: Battle, o: _Orders) -> None:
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
