"""The built-in scripted AI that drives the enemy team, and a focus-fire policy for the allies.

Difficulties (all deterministic):

* ``"easy"``: attack the closest opponent in range, else walk toward the allies' side.
* ``"normal"`` (default): attack the closest opponent in range, else advance on the nearest
  visible opponent, else walk toward the allies' side (the issue's rule, SMAX's heuristic).
* ``"hard"``: as ``"normal"``, but focus the in-range opponent with the least hit points
  plus shields.

Medivacs heal the most damaged non-medivac teammate in sight, else follow the nearest one.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.skirmish import sim
from cmarl_envs.skirmish.sim import AIR, ATTACK, HEAL, HEALS, HITS_AIR, HP, MOVE, SHOOT_RANGE, SIGHT, STOP, Battle

DIFFICULTIES: tuple[str, ...] = ("easy", "normal", "hard")


def can_attack(bt: Battle, dist: NDArray[np.float64]) -> NDArray[np.bool_]:
    """``[B, U, U]`` unit i may attack unit j now: alive opponents, in SMACv2's masked range."""
    ut, alive = bt.utype, bt.alive
    opp = bt.team[:, None] != bt.team[None, :]
    air_ok = HITS_AIR[ut][:, :, None] | ~AIR[ut][:, None, :]
    ok = alive[:, :, None] & alive[:, None, :] & opp[None] & air_ok & ~HEALS[ut][:, :, None]
    return ok & (dist <= SHOOT_RANGE[ut][:, :, None])


def can_heal(bt: Battle, dist: NDArray[np.float64]) -> NDArray[np.bool_]:
    """``[B, U, U]`` unit i (a medivac) may heal unit j: a live non-medivac teammate in range."""
    ut, alive = bt.utype, bt.alive
    n = dist.shape[1]
    mate = (bt.team[:, None] == bt.team[None, :]) & ~np.eye(n, dtype=bool)
    ok = alive[:, :, None] & alive[:, None, :] & mate[None] & HEALS[ut][:, :, None] & ~HEALS[ut][:, None, :]
    return ok & (dist <= SHOOT_RANGE[ut][:, :, None])


def scripted_orders(
    bt: Battle, side: int, difficulty: str, goal: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """``(kind, direction, target)`` ``[B, U]`` orders for the units of team ``side``.

    :param goal: ``[B, 2]`` where the side walks when it sees no opponent.
    """
    if difficulty not in DIFFICULTIES:
        raise ValueError(f"difficulty={difficulty!r}: expected one of {DIFFICULTIES}")
    dist = bt.dist()
    ut, alive = bt.utype, bt.alive
    n = dist.shape[1]
    inf = np.inf
    shootable = can_attack(bt, dist)
    if difficulty == "hard":
        score = np.where(shootable, (bt.hp + bt.shield)[:, None, :], inf)
    else:
        score = np.where(shootable, dist, inf)
    in_range = shootable.any(2)
    best = score.argmin(2)
    opp = (bt.team[:, None] != bt.team[None, :])[None] & alive[:, None, :] & alive[:, :, None]
    air_ok = HITS_AIR[ut][:, :, None] | ~AIR[ut][:, None, :]
    visible = opp & air_ok & (dist < SIGHT[ut][:, :, None])
    seen = visible.any(2) & (difficulty != "easy")
    nearest = np.where(visible, dist, inf).argmin(2)

    heading = goal[:, None, :] - bt.pos  # [B, U, 2]
    direction = (heading[:, :, None, :] * sim.DIRECTIONS[None, None]).sum(-1).argmax(2)
    kind = np.full((bt.hp.shape[0], n), MOVE, np.int64)
    kind = np.where(seen, ATTACK, kind)
    kind = np.where(in_range, ATTACK, kind)
    target = np.where(in_range, best, nearest)
    # Medivacs: heal the most damaged teammate in sight, else follow the nearest teammate.
    mate = (bt.team[:, None] == bt.team[None, :]) & ~np.eye(n, dtype=bool)
    patient = mate[None] & alive[:, None, :] & ~HEALS[ut][:, None, :]
    missing = np.where(patient & (dist < SIGHT[ut][:, :, None]), (HP[ut] - bt.hp)[:, None, :], -1.0)
    nearest_mate = np.where(patient, dist, inf).argmin(2)
    hurt = missing.max(2) > 0
    medivac = HEALS[ut]
    kind = np.where(medivac & patient.any(2), HEAL, np.where(medivac, STOP, kind))
    target = np.where(medivac, np.where(hurt, missing.argmax(2), nearest_mate), target)
    mine = bt.team[None, :] == side
    return np.where(mine, kind, STOP), np.where(mine, direction, 0), np.where(mine, target, 0)


def focus_fire_actions(bt: Battle, n_allies: int, mask: NDArray[np.int8]) -> NDArray[np.int64]:
    """``[B, n_allies]`` env actions of a focus-fire ally policy (entity order).

    Every ally attacks the allowed enemy with the least hit points plus shields; with none
    in range it advances on the closest living enemy; medivacs heal the most damaged ally
    in range; the dead take no-op.
    """
    B, _, A = mask.shape
    dist = bt.dist()
    enemies = np.arange(n_allies, bt.hp.shape[1])
    left = (bt.hp + bt.shield)[:, enemies]  # [B, n_e]
    slots = mask[:, :, 6 : 6 + len(enemies)].astype(bool)
    medivac = HEALS[bt.utype[:, :n_allies]]
    weakest = np.where(slots, left[:, None, :], np.inf).argmin(2)
    attack = slots.any(2) & ~medivac
    missing = (HP[bt.utype] - bt.hp)[:, :n_allies]
    heal_slots = mask[:, :, 6 : 6 + n_allies].astype(bool)
    patient = np.where(heal_slots, missing[:, None, :], -1.0).argmax(2)
    e_alive = bt.alive[:, enemies]
    closest = np.where(e_alive[:, None, :], dist[:, :n_allies][:, :, enemies], np.inf).argmin(2)
    to = bt.pos[np.arange(B)[:, None], enemies[closest]] - bt.pos[:, :n_allies]
    move = 2 + (to[:, :, None, :] * sim.DIRECTIONS[None, None]).sum(-1).argmax(2)
    move_ok = np.take_along_axis(mask, move[..., None], 2)[..., 0].astype(bool)
    act = np.where(move_ok, move, 1)
    act = np.where(attack, 6 + weakest, act)
    act = np.where(medivac & heal_slots.any(2), 6 + patient, act)
    return np.where(bt.alive[:, :n_allies], act, 0)
