"""The combat kernel: B battles stepped as ``[B, U]`` arrays in one compiled call.

Units ``0 .. n_allies - 1`` are the allies (team 0), the rest the enemies (team 1). One
env step is :data:`TICKS_PER_STEP` ticks of :data:`DT` seconds: SMACv2's 8 game loops, at
SC2's "Faster" speed 8 / 22.4 = 0.357 s (:data:`STEP_SECONDS`). Each tick, every alive unit
follows its order (stop, move in a cardinal direction, attack or heal a unit): an attacker
out of reach walks to its target, in reach it fires when its cooldown is over. Damage is
summed over attackers (focus fire stacks), shields absorb it first, armor reduces each hit
that reaches hit points; a baneling killed bursts where it dies. Heals reach only units
still alive after the tick's damage. Shields, Zerg health and medivac energy regenerate.
Then ground units are pushed apart and clamped to the map. The agents' units are SMACv2's
map copies (:data:`AGENT_HP`, :data:`AGENT_SPEED`; :func:`max_hp`).

:func:`step` runs all ticks of all battles in one numba-compiled call
(:mod:`cmarl_envs.skirmish._kernel`, fed :data:`TABLE` and :data:`CONSTANTS`); the numpy
kernel it replaced is kept in :mod:`cmarl_envs.skirmish.sim_reference`, and the two agree
bit for bit (``tests/cmarl_envs/skirmish/test_kernel.py``). This module also holds the
unit lookup tables, :class:`Battle` and the numpy :func:`splash_victims`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.skirmish import _kernel
from cmarl_envs.skirmish import units as U
from cmarl_envs.skirmish.scenarios import MAP_SIZE

DT = 1 / 22.4  # seconds per tick: one game loop at "Faster" speed
TICKS_PER_STEP = 8  # SMACv2's step_mul
STEP_SECONDS = TICKS_PER_STEP * DT  # 0.357 s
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
AGENT_HP = U.type_table("hp_of_agents")  # the agents' copies' full health (SMACv2's map)
AGENT_SPEED = U.type_table("speed_of_agents")
REGEN = U.type_table("regen")  # hit points per second
LINE_DEPTH = 0.15  # half-depth of the colossus's line splash


def max_hp(utype: NDArray[np.int64], team: NDArray[np.int64]) -> NDArray[np.float64]:
    """``[B, U]`` full health of every unit: the agents' copies (team 0) or the standard units."""
    return np.where(team == 0, AGENT_HP[utype], HP[utype])


def speed(utype: NDArray[np.int64], team: NDArray[np.int64]) -> NDArray[np.float64]:
    """``[B, U]`` speed of every unit: the agents' copies (team 0) or the standard units."""
    return np.where(team == 0, AGENT_SPEED[utype], SPEED[utype])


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
        self.hp[b] = max_hp(types, self.team)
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


#: ``[9, len(COLUMNS)]`` the type table the compiled code reads (:data:`cmarl_envs.skirmish._kernel.COLUMNS`).
_COLUMN_TABLES = {
    "hp": HP,
    "shield": SHIELD,
    "armor": ARMOR,
    "damage": DAMAGE,
    "hits": HITS,
    "bonus": BONUS,
    "bonus_light": BONUS_LIGHT,
    "bonus_armored": BONUS_ARMORED,
    "light": LIGHT,
    "armored": ARMORED,
    "air": AIR,
    "hits_air": HITS_AIR,
    "heals": HEALS,
    "line_splash": LINE_SPLASH,
    "radius_splash": RADIUS_SPLASH,
    "splash_size": SPLASH_SIZE,
    "suicide": SUICIDE,
    "cooldown": COOLDOWN,
    "attack_range": REACH,
    "shoot_range": SHOOT_RANGE,
    "sight": SIGHT,
    "speed": SPEED,
    "radius": RADIUS,
    "cooldown_norm": COOLDOWN_NORM,
    "agent_hp": AGENT_HP,
    "agent_speed": AGENT_SPEED,
    "regen": REGEN,
}
TABLE = np.ascontiguousarray(np.stack([_COLUMN_TABLES[c].astype(np.float64) for c in _kernel.COLUMNS], 1))


def constants(dt: float = DT) -> NDArray[np.float64]:
    """The constants the compiled code reads, in the order of :data:`cmarl_envs.skirmish._kernel.CONSTANTS`.

    :param dt: seconds per tick.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt={dt!r}: expected a positive number of seconds per tick")
    return np.array(
        [
            dt,
            MAP_SIZE,
            U.MIN_DAMAGE,
            U.SHIELD_REGEN,
            U.SHIELD_REGEN_DELAY,
            U.MEDIVAC_ENERGY_REGEN,
            U.MEDIVAC_ENERGY_MAX,
            U.HEAL_PER_ENERGY,
            LINE_DEPTH,
        ]
    )


#: :func:`constants` at the default clock.
CONSTANTS = constants()


def step(
    battle: Battle,
    kind: NDArray[np.int64],
    direction: NDArray[np.int64],
    target: NDArray[np.int64],
    ticks: int = TICKS_PER_STEP,
    dt: float = DT,
) -> Battle:
    """Advance every battle ``ticks`` ticks under fixed orders; updates ``battle`` in place.

    Compiled (:func:`cmarl_envs.skirmish._kernel.step_battles`), equal bit for bit to the numpy
    reference :func:`cmarl_envs.skirmish.sim_reference.step`.

    :param kind: ``[B, U]`` order: :data:`STOP`, :data:`MOVE`, :data:`ATTACK` or :data:`HEAL`.
    :param direction: ``[B, U]`` move direction, an index into :data:`DIRECTIONS`.
    :param target: ``[B, U]`` the unit index attacked or healed.
    :param dt: seconds per tick.
    :return: ``battle``.
    """
    own_arrays(battle)
    _kernel.step_battles(
        battle.team,
        battle.utype,
        battle.pos,
        battle.hp,
        battle.shield,
        battle.cooldown,
        battle.energy,
        battle.since_damage,
        _ints(kind),
        _ints(direction),
        _ints(target),
        int(ticks),
        TABLE,
        CONSTANTS if dt == DT else constants(dt),
    )
    return battle


def _ints(a: NDArray[np.int64]) -> NDArray[np.int64]:
    if isinstance(a, np.ndarray) and a.dtype == np.int64 and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, np.int64)


def own_arrays(bt: Battle) -> None:
    """Make the state arrays writable contiguous arrays of their own, so ticks can update them in place."""
    arrays = (bt.team, bt.utype, bt.pos, bt.hp, bt.shield, bt.cooldown, bt.energy, bt.since_damage)
    checked = bt.__dict__.get("_owned")
    if checked is not None and all(a is c for a, c in zip(arrays, checked)):
        return  # the very arrays checked last time (held there, so no other array can take their ids)
    for name in ("pos", "hp", "shield", "cooldown", "energy", "since_damage"):
        a = getattr(bt, name)
        if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable):
            setattr(bt, name, np.array(a, np.float64))
    for name in ("team", "utype"):
        a = getattr(bt, name)
        if not (isinstance(a, np.ndarray) and a.dtype == np.int64 and a.flags.c_contiguous):
            setattr(bt, name, np.ascontiguousarray(a, np.int64))
    bt.__dict__["_owned"] = (bt.team, bt.utype, bt.pos, bt.hp, bt.shield, bt.cooldown, bt.energy, bt.since_damage)


def _norm(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.linalg.norm(v, axis=-1)`` of 2-vectors (the same sum, so the same bits), with less overhead."""
    sq = v * v
    return np.sqrt(sq[..., 0] + sq[..., 1])


def splash_victims(bt: Battle, b: NDArray[np.int64], i: NDArray[np.int64], tgt: NDArray[np.int64]) -> NDArray:
    """``[K, U]`` the units hit by the shots of K splashing attackers ``(b[k], i[k])`` on ``tgt[k]``."""
    K = len(b)
    ut_att, ut_vic = bt.utype[b, i], bt.utype[b]  # [K], [K, U]
    pos, p_att, p_tgt = bt.pos[b], bt.pos[b, i], bt.pos[b, tgt]  # [K, U, 2], [K, 2], [K, 2]
    same_side = (bt.team[None, :] == bt.team[tgt][:, None]) & bt.alive[b] & ~AIR[ut_vic]
    size, r = SPLASH_SIZE[ut_att][:, None], RADIUS[ut_vic]
    hit = np.zeros((K, bt.hp.shape[1]), bool)
    is_radial, is_line = RADIUS_SPLASH[ut_att], LINE_SPLASH[ut_att]
    if is_radial.any():
        # Baneling: everything on the target's side within the splash radius of the baneling.
        hit |= is_radial[:, None] & (_norm(pos - p_att[:, None]) <= size)
    if is_line.any():
        # Colossus: a line across the shot at the target, 2 * 1.4 wide and 2 * 0.15 deep.
        shot = p_tgt - p_att
        shot = shot / np.maximum(_norm(shot), 1e-9)[:, None]
        v = pos - p_tgt[:, None]  # victim - target point
        along = np.abs(v[..., 0] * shot[:, None, 0] + v[..., 1] * shot[:, None, 1])
        across = np.abs(v[..., 0] * shot[:, None, 1] - v[..., 1] * shot[:, None, 0])
        hit |= is_line[:, None] & (along <= LINE_DEPTH + r) & (across <= size + r)
    hit &= same_side
    hit[np.arange(K), tgt] = True
    return hit
