"""The built-in scripted AI that drives the enemy team, and a focus-fire policy for the allies.

Difficulties (all deterministic):

* ``"smacv2"`` (default): SMACv2's map script (``MapScript.galaxy`` of ``32x32_flat.SC2Map``,
  a trigger every 0.5 game seconds, which is one env step): each idle unit is ordered to
  attack the closest opponent anywhere on the map and keeps that target until it dies
  (:func:`smacv2_orders`). Medivacs cannot take an attack order and stay idle.
* ``"easy"``: attack the closest opponent in range, else walk toward the allies' side.
* ``"normal"``: attack the closest opponent in range, else advance on the nearest visible
  opponent, else walk toward the allies' side (SMAX's heuristic; this family's v0 default,
  which retargets every step).
* ``"hard"``: as ``"normal"``, but focus the in-range opponent with the least hit points
  plus shields.

Under the three heuristics medivacs heal the most damaged non-medivac teammate in sight,
else follow the nearest one.

The env runs compiled copies of :func:`smacv2_orders` and :func:`scripted_orders`
(``_smacv2`` and ``_scripted`` in :mod:`cmarl_envs.skirmish._kernel`) and of
:func:`can_attack` / :func:`can_heal` in its action mask; these numpy versions are the
reference it is checked against, bit for bit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.skirmish import _kernel, sim
from cmarl_envs.skirmish.sim import AIR, ATTACK, HEAL, HEALS, HITS_AIR, MOVE, SHOOT_RANGE, SIGHT, STOP, Battle, max_hp

#: the enemy AIs, by name; their codes are those of ``_kernel.env_step``.
DIFFICULTY_CODES = {"easy": _kernel.EASY, "normal": _kernel.NORMAL, "hard": _kernel.HARD, "smacv2": _kernel.SMACV2}
DIFFICULTIES: tuple[str, ...] = ("smacv2", "easy", "normal", "hard")
HEURISTICS: tuple[str, ...] = ("easy", "normal", "hard")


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
        self.max_hp = max_hp(ut, bt.team)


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

    :param difficulty: one of :data:`HEURISTICS` (for ``"smacv2"`` see :func:`smacv2_orders`).
    :param goal: ``[B, 2]`` where the side walks when it sees no opponent.
    :param dist: ``bt.dist()``, and ``shootable`` ``can_attack(bt, dist)``, when the caller has them.
    """
    if difficulty not in HEURISTICS:
        raise ValueError(f"difficulty={difficulty!r}: expected one of {HEURISTICS}")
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


def smacv2_orders(
    bt: Battle, side: int, held: NDArray[np.int64], dist: NDArray[np.float64] | None = None
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """``(kind, direction, target)`` ``[B, U]`` orders of team ``side`` under SMACv2's map script.

    The script (every 0.5 game seconds, one env step) orders each idle unit to attack the
    opponent closest to it anywhere on the map; the unit keeps that order until its target
    dies. A medivac cannot take the order and stays idle. Where the closest opponent is a
    flier the unit cannot hit, SC2 rejects the order: the unit stays idle and, as idle SC2
    units do, fires at the closest opponent it can hit within its range, if any (not held).

    :param held: ``[B, U]`` each unit's target from the script (-1: none); updated in place.
    :param dist: ``bt.dist()``, when the caller has it.
    """
    if dist is None:
        dist = bt.dist()
    B, n = bt.hp.shape
    p = pairs(bt)
    alive = bt.alive
    rows = np.arange(B)[:, None]
    mine = (bt.team[None, :] == side) & alive & ~p.heals  # [B, U] units that take orders
    keep = mine & (held >= 0) & alive[rows, np.maximum(held, 0)]
    opponent = (bt.team[None, :] != bt.team[:, None])[None] & alive[:, None, :]  # [B, U, U]
    closest = np.where(opponent, dist, np.inf).argmin(2)
    has_opponent = opponent.any(2)
    hittable = p.opp_ok[rows, np.arange(n)[None, :], closest]  # the closest one can be hit by it
    ordered = mine & ~keep & has_opponent & hittable
    in_range = p.opp_ok & opponent & (dist <= p.shoot_range)
    near = np.where(in_range, dist, np.inf).argmin(2)
    fallback = mine & ~keep & has_opponent & ~hittable & in_range.any(2)
    held[...] = np.where(keep, held, np.where(ordered, closest, -1))
    target = np.where(keep | ordered, held, np.where(fallback, near, 0))
    kind = np.where(keep | ordered | fallback, ATTACK, STOP)
    return kind, np.zeros_like(kind), target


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
    missing = (max_hp(bt.utype, bt.team) - bt.hp)[:, :n_allies]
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
