"""The built-in scripted AI that drives the enemy team, and a focus-fire policy for the allies.

Difficulties (all deterministic):

* ``"easy"``: attack the closest opponent in range, else walk toward the allies' side.
* ``"normal"`` (default): attack the closest opponent in range, else advance on the nearest
  visible opponent, else walk toward the allies' side (the issue's rule, SMAX's heuristic).
* ``"hard"``: as ``"normal"``, but focus the in-range opponent with the least hit points
  plus shields.

Medivacs heal the most damaged non-medivac teammate in sight, else follow the nearest one.

The env runs a compiled copy of :func:`scripted_orders` (``_scripted`` in
:mod:`cmarl_envs.skirmish._kernel`) and of :func:`can_attack` / :func:`can_heal` in its
action mask; these numpy versions are the reference it is checked against, bit for bit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.skirmish import sim
from cmarl_envs.skirmish.sim import AIR, ATTACK, HEAL, HEALS, HITS_AIR, HP, MOVE, SHOOT_RANGE, SIGHT, STOP, Battle

DIFFICULTIES: tuple[str, ...] = ("easy", "normal", "hard")


class _Pairs:
    """Per-episode ``[B, U, U]`` masks of who may target whom, before range and health."""

    def __init__(self, bt: Battle) -> None:
        ut = bt.utype
        n = ut.shape[1]
        self.key = (ut.shape, ut.tobytes(), bt.team.tobytes())
        opp = (bt.team[:, None] != bt.team[None, :])[None]
        mate = ((bt.team[:, None] == bt.team[None, :]) & ~np.eye(n, dtype=bool))[None]
        air_ok = HITS_AIR[ut][:, :, None] | ~AIR[ut][:, None, :]
        heals = HEALS[ut]
        self.heals = heals
        self.has_heals = bool(heals.any())
        self.opp_ok = opp & air_ok  # an opponent it can hit
        self.attack_ok = self.opp_ok & ~heals[:, :, None]
        self.heal_ok = mate & heals[:, :, None] & ~heals[:, None, :]
        self.mate = mate
        self.shoot_range = SHOOT_RANGE[ut][:, :, None]
        self.sight = SIGHT[ut][:, :, None]
        self.max_hp = HP[ut]


def pairs(bt: Battle) -> _Pairs:
    """The cached :class:`_Pairs` of ``bt``, rebuilt when its types change."""
    c = getattr(bt, "_pairs_cache", None)
    if c is None or c.key != (bt.utype.shape, bt.utype.tobytes(), bt.team.tobytes()):
        c = _Pairs(bt)
        bt._pairs_cache = c  # type: ignore[attr-defined]
    return c


def _both_alive(alive: NDArray[np.bool_]) -> NDArray[np.bool_]:
    return alive[:, :, None] & alive[:, None, :]


def can_attack(bt: Battle, dist: NDArray[np.float64], both_alive: NDArray[np.bool_] | None = None) -> NDArray[np.bool_]:
    """``[B, U, U]`` unit i may attack unit j now: alive opponents, in SMACv2's masked range."""
    p = pairs(bt)
    ok = p.attack_ok & (_both_alive(bt.alive) if both_alive is None else both_alive)
    ok &= dist <= p.shoot_range
    return ok


def can_heal(bt: Battle, dist: NDArray[np.float64], both_alive: NDArray[np.bool_] | None = None) -> NDArray[np.bool_]:
    """``[B, U, U]`` unit i (a medivac) may heal unit j: a live non-medivac teammate in range."""
    p = pairs(bt)
    ok = p.heal_ok & (_both_alive(bt.alive) if both_alive is None else both_alive)
    ok &= dist <= p.shoot_range
    return ok


def scripted_orders(
    bt: Battle,
    side: int,
    difficulty: str,
    goal: NDArray[np.float64],
    dist: NDArray[np.float64] | None = None,
    shootable: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """``(kind, direction, target)`` ``[B, U]`` orders for the units of team ``side``.

    :param goal: ``[B, 2]`` where the side walks when it sees no opponent.
    :param dist: ``bt.dist()``, and ``shootable`` ``can_attack(bt, dist)``, when the caller has them.
    """
    if difficulty not in DIFFICULTIES:
        raise ValueError(f"difficulty={difficulty!r}: expected one of {DIFFICULTIES}")
    if dist is None:
        dist = bt.dist()
    p = pairs(bt)
    alive = bt.alive
    both = _both_alive(alive)
    inf = np.inf
    if shootable is None:
        shootable = can_attack(bt, dist, both)
    if difficulty == "hard":
        score = np.where(shootable, (bt.hp + bt.shield)[:, None, :], inf)
    else:
        score = np.where(shootable, dist, inf)
    in_range = shootable.any(2)
    best = score.argmin(2)
    visible = p.opp_ok & both
    visible &= dist < p.sight
    nearest = np.where(visible, dist, inf).argmin(2)

    heading = goal[:, None, :] - bt.pos  # [B, U, 2]
    direction = (heading[:, :, None, :] * sim.DIRECTIONS[None, None]).sum(-1).argmax(2)
    if difficulty == "easy":
        kind = np.where(in_range, ATTACK, MOVE)
    else:
        kind = np.where(in_range | visible.any(2), ATTACK, MOVE)
    target = np.where(in_range, best, nearest)
    if p.has_heals:
        # Medivacs: heal the most damaged teammate in sight, else follow the nearest teammate.
        ut = bt.utype
        patient = p.mate & alive[:, None, :] & ~HEALS[ut][:, None, :]
        missing = np.where(patient & (dist < p.sight), (p.max_hp - bt.hp)[:, None, :], -1.0)
        nearest_mate = np.where(patient, dist, inf).argmin(2)
        hurt = missing.max(2) > 0
        medivac = p.heals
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
