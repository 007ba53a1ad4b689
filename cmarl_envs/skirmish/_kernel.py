"""The compiled (numba) hot paths of the skirmish family: the combat ticks, the enemy AIs
(the heuristics and SMACv2's map script), the env's orders and reward, SMACv2's enemy
spotting (its observation quirk), and the observations, state and action mask.

Everything here loops over battles and units inside compiled code and repeats the numpy
reference's floating-point operations in the same order (``sim_reference`` for the kernel,
``ai``, ``spotting`` and ``env_reference`` for the rest), so the results are equal bit for
bit. Sums that numpy reduces (push-apart, the reward's health totals) use :func:`_np_sum`,
numpy's pairwise summation.

The unit statistics and constants come in as arrays (:data:`COLUMNS`, :data:`CONSTANTS`),
not as globals: numba's on-disk cache is keyed on this file only, so values frozen from
another module would go stale when that module changes.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from cmarl_envs.core.cache import key_numba_cache_by_content, notify_first_compile

# compiled on first use: ~16-27 s on 2 cores with no cache, then loaded from NUMBA_CACHE_DIR
key_numba_cache_by_content()  # a copy of the same source loads the same compiled code
notify_first_compile(__name__, "the skirmish kernels", "about 15-30 s on 2 cores")

#: columns of the ``[9, len(COLUMNS)]`` type table, one per :class:`~cmarl_envs.skirmish.units.UnitType` field.
COLUMNS = (
    "hp",
    "shield",
    "armor",
    "damage",
    "hits",
    "bonus",
    "bonus_light",
    "bonus_armored",
    "light",
    "armored",
    "air",
    "hits_air",
    "heals",
    "line_splash",
    "radius_splash",
    "splash_size",
    "suicide",
    "cooldown",
    "attack_range",
    "shoot_range",
    "sight",
    "speed",
    "radius",
    "cooldown_norm",
    "agent_hp",
    "agent_speed",
    "regen",
)
(
    T_HP,
    T_SHIELD,
    T_ARMOR,
    T_DAMAGE,
    T_HITS,
    T_BONUS,
    T_BONUS_LIGHT,
    T_BONUS_ARMORED,
    T_LIGHT,
    T_ARMORED,
    T_AIR,
    T_HITS_AIR,
    T_HEALS,
    T_LINE_SPLASH,
    T_RADIUS_SPLASH,
    T_SPLASH_SIZE,
    T_SUICIDE,
    T_COOLDOWN,
    T_REACH,
    T_SHOOT_RANGE,
    T_SIGHT,
    T_SPEED,
    T_RADIUS,
    T_COOLDOWN_NORM,
    T_AGENT_HP,
    T_AGENT_SPEED,
    T_REGEN,
) = range(len(COLUMNS))

#: entries of the constants vector.
CONSTANTS = (
    "dt",
    "map_size",
    "min_damage",
    "shield_regen",
    "shield_regen_delay",
    "energy_regen",
    "energy_max",
    "heal_per_energy",
    "line_depth",
)
(K_DT, K_MAP, K_MIN_DAMAGE, K_SHIELD_REGEN, K_REGEN_DELAY, K_ENERGY_REGEN, K_ENERGY_MAX, K_HEAL_PER_ENERGY, K_LINE) = (
    range(len(CONSTANTS))
)

STOP, MOVE, ATTACK, HEAL = 0, 1, 2, 3
N_MOVES = 6
#: the enemy AI's codes in ``env_step``: the heuristic difficulties, then SMACv2's map script.
EASY, NORMAL, HARD, SMACV2 = 0, 1, 2, 3

jit = numba.njit(cache=True, nogil=True, error_model="numpy")
#: for the pieces of a compiled loop: inlined, so no reference counting of array arguments per call.
inline = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")


@inline
def _max_hp(tab, u, t):
    """Full health of a unit of type ``u`` on team ``t`` (the agents' copies differ: SMACv2's map)."""
    return tab[u, T_AGENT_HP] if t == 0 else tab[u, T_HP]


@jit
def _np_sum(a, n):
    """``a[:n].sum()`` as numpy sums a contiguous float64 row (pairwise, 8 accumulators)."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    if n <= 128:
        r0, r1, r2, r3 = a[0], a[1], a[2], a[3]
        r4, r5, r6, r7 = a[4], a[5], a[6], a[7]
        i = 8
        while i < n - n % 8:
            r0 += a[i]
            r1 += a[i + 1]
            r2 += a[i + 2]
            r3 += a[i + 3]
            r4 += a[i + 4]
            r5 += a[i + 5]
            r6 += a[i + 6]
            r7 += a[i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _np_sum(a, n2) + _np_sum(a[n2:], n - n2)


# ---------------------------------------------------------------------------------- combat kernel
@jit
def step_battles(team, utype, pos, hp, shield, cooldown, energy, since, kind, direction, target, ticks, tab, k):  # noqa: C901
    """``ticks`` ticks of every battle under fixed orders, in place (see :func:`cmarl_envs.skirmish.sim.step`)."""
    B, n = hp.shape
    dt = k[K_DT]
    map_size = k[K_MAP]
    regen_step = k[K_SHIELD_REGEN] * dt
    energy_step = k[K_ENERGY_REGEN] * dt
    heal_per_energy = k[K_HEAL_PER_ENERGY]
    tgt = np.empty(n, np.int64)
    wants = np.empty(n, np.bool_)
    reach = np.empty(n)
    mx = np.empty(n)
    my = np.empty(n)
    target_damage = np.empty(n)
    alive = np.empty(n, np.bool_)
    fire = np.empty(n, np.bool_)
    heal = np.empty(n, np.bool_)
    burst = np.empty(n, np.bool_)
    burst_done = np.empty(n, np.bool_)
    dx = np.empty(n)
    dy = np.empty(n)
    raw = np.empty(n)
    hits = np.empty(n)
    amount = np.empty(n)
    received = np.empty(n)
    scale = np.empty(n)
    full = np.empty(n)
    ground = np.empty(n, np.bool_)
    radius = np.empty(n)
    step_len = np.empty(n)
    terms = np.empty((2, n, n))
    touched = np.empty(n, np.bool_)
    live = np.empty(n, np.int64)
    compact = np.empty((3, n))
    for b in range(B):
        # --- what stays fixed over the ticks: orders and types
        for i in range(n):
            ti = min(max(target[b, i], 0), n - 1)
            tgt[i] = ti
            ki = kind[b, i]
            wants[i] = (ki == ATTACK or ki == HEAL) and ti != i
            u, tu = utype[b, i], utype[b, ti]
            reach[i] = tab[u, T_REACH] + tab[u, T_RADIUS] + tab[tu, T_RADIUS]
            ground[i] = tab[u, T_AIR] == 0
            radius[i] = tab[u, T_RADIUS]
            full[i] = _max_hp(tab, u, team[i])
            sl = (tab[u, T_AGENT_SPEED] if team[i] == 0 else tab[u, T_SPEED]) * dt
            step_len[i] = sl
            mx[i] = 0.0
            my[i] = 0.0
            if ki == MOVE:
                d = min(max(direction[b, i], 0), 3)
                if d == 0:
                    my[i] = sl
                elif d == 1:
                    my[i] = -sl
                elif d == 2:
                    mx[i] = sl
                else:
                    mx[i] = -sl
            bonus = 0.0
            if (tab[u, T_BONUS_LIGHT] > 0 and tab[tu, T_LIGHT] > 0) or (
                tab[u, T_BONUS_ARMORED] > 0 and tab[tu, T_ARMORED] > 0
            ):
                bonus = tab[u, T_BONUS]
            target_damage[i] = tab[u, T_HITS] * (tab[u, T_DAMAGE] + bonus)
        for _ in range(ticks):
            for i in range(n):
                alive[i] = hp[b, i] > 0
            any_fire = False
            any_heal = False
            # cooldowns; fire, heal or walk from the positions at the start of the tick
            for i in range(n):
                c = cooldown[b, i] - dt
                cooldown[b, i] = c if c > 0.0 else 0.0
                fire[i] = False
                heal[i] = False
                dx[i] = 0.0
                dy[i] = 0.0
                if not alive[i]:
                    continue
                ti = tgt[i]
                if wants[i] and alive[ti]:
                    tx = pos[b, ti, 0] - pos[b, i, 0]
                    ty = pos[b, ti, 1] - pos[b, i, 1]
                    dist = math.sqrt(tx * tx + ty * ty)
                    if dist <= reach[i]:
                        if kind[b, i] == ATTACK:
                            if cooldown[b, i] <= 0.0:
                                fire[i] = True
                                any_fire = True
                        else:
                            heal[i] = True
                            any_heal = True
                    else:  # walk to the target
                        m = max(dist, 1e-9)
                        dx[i] = (tx / m) * step_len[i]
                        dy[i] = (ty / m) * step_len[i]
                else:
                    dx[i] = mx[i]
                    dy[i] = my[i]
            for i in range(n):
                if dx[i] != 0.0:
                    pos[b, i, 0] = pos[b, i, 0] + dx[i]
                if dy[i] != 0.0:
                    pos[b, i, 1] = pos[b, i, 1] + dy[i]

            if any_fire:
                _shots(b, n, team, utype, pos, tgt, alive, fire, target_damage, raw, hits, tab, k)
                _apply_raw(b, n, utype, hp, shield, since, raw, hits, tab, k)
                _death_bursts(
                    b, n, team, utype, pos, hp, shield, since, alive, fire, burst, burst_done, raw, hits, tab, k
                )
            if any_heal:
                # a heal needs a healer and a patient alive after this tick's damage: the dead stay dead
                for i in range(n):
                    received[i] = 0.0
                for i in range(n):
                    amount[i] = 0.0
                    if heal[i] and not (hp[b, i] > 0 and hp[b, tgt[i]] > 0):
                        heal[i] = False
                    if heal[i]:
                        amount[i] = min(tab[utype[b, i], T_DAMAGE] * dt, energy[b, i] * heal_per_energy)
                        received[tgt[i]] += amount[i]
                for j in range(n):
                    scale[j] = 0.0
                    if received[j] > 0:
                        scale[j] = min(1.0, (full[j] - hp[b, j]) / max(received[j], 1e-9))
                        hp[b, j] = hp[b, j] + received[j] * scale[j]
                for i in range(n):
                    if heal[i]:
                        used = amount[i] * scale[tgt[i]]
                        energy[b, i] = energy[b, i] - used / heal_per_energy
            if any_fire:
                for i in range(n):
                    if fire[i]:
                        u = utype[b, i]
                        cooldown[b, i] = tab[u, T_COOLDOWN]
                        if tab[u, T_SUICIDE] > 0:
                            hp[b, i] = 0.0
            for i in range(n):
                alive[i] = hp[b, i] > 0
            # shields regenerate some seconds after the last damage; Zerg health; medivac energy
            delay = k[K_REGEN_DELAY]
            energy_max = k[K_ENERGY_MAX]
            for i in range(n):
                sd = since[b, i] + dt
                since[b, i] = sd
                u = utype[b, i]
                if alive[i] and sd >= delay:
                    shield[b, i] = min(shield[b, i] + regen_step, tab[u, T_SHIELD])
                if alive[i] and tab[u, T_REGEN] > 0:
                    hp[b, i] = min(hp[b, i] + tab[u, T_REGEN] * dt, full[i])
                if alive[i] and tab[u, T_HEALS] > 0:
                    energy[b, i] = min(energy[b, i] + energy_step, energy_max)
                else:
                    energy[b, i] = 0.0
            _push_apart(b, n, pos, alive, ground, radius, terms, touched, live, compact)
            for i in range(n):
                r = radius[i]
                hi = map_size - r
                for a in range(2):
                    p = pos[b, i, a]
                    p = p if p > r else r
                    pos[b, i, a] = p if p < hi else hi


@inline
def _bonus(tab, u, vu):
    """Attacker type ``u``'s bonus damage per hit against victim type ``vu``."""
    if (tab[u, T_BONUS_LIGHT] > 0 and tab[vu, T_LIGHT] > 0) or (tab[u, T_BONUS_ARMORED] > 0 and tab[vu, T_ARMORED] > 0):
        return tab[u, T_BONUS]
    return 0.0


@inline
def _shots(b, n, team, utype, pos, tgt, alive, fire, target_damage, raw, hits, tab, k):  # noqa: C901
    """This tick's raw damage and hits per unit: single-target shots, then splash, in attacker order."""
    for j in range(n):
        raw[j] = 0.0
        hits[j] = 0.0
    any_splash = False
    for i in range(n):  # single-target shots first, in attacker order
        if fire[i]:
            u = utype[b, i]
            if tab[u, T_LINE_SPLASH] > 0 or tab[u, T_RADIUS_SPLASH] > 0:
                any_splash = True
            else:
                raw[tgt[i]] += target_damage[i]
                hits[tgt[i]] += tab[u, T_HITS]
    if any_splash:
        line_depth = k[K_LINE]
        for i in range(n):  # then the splash, in attacker order
            if not fire[i]:
                continue
            u = utype[b, i]
            radial, line = tab[u, T_RADIUS_SPLASH] > 0, tab[u, T_LINE_SPLASH] > 0
            if not (radial or line):
                continue
            ti = tgt[i]
            ax, ay = pos[b, i, 0], pos[b, i, 1]
            px, py = pos[b, ti, 0], pos[b, ti, 1]
            size = tab[u, T_SPLASH_SIZE]
            sx = px - ax
            sy = py - ay
            norm = max(math.sqrt(sx * sx + sy * sy), 1e-9)
            sx = sx / norm
            sy = sy / norm
            for j in range(n):
                vu = utype[b, j]
                hit = j == ti
                if not hit and team[j] == team[ti] and alive[j] and tab[vu, T_AIR] == 0:
                    r = tab[vu, T_RADIUS]
                    if radial:
                        ex = pos[b, j, 0] - ax
                        ey = pos[b, j, 1] - ay
                        hit = math.sqrt(ex * ex + ey * ey) <= size
                    if line and not hit:
                        vx = pos[b, j, 0] - px
                        vy = pos[b, j, 1] - py
                        along = abs(vx * sx + vy * sy)
                        across = abs(vx * sy - vy * sx)
                        hit = along <= line_depth + r and across <= size + r
                if hit:
                    raw[j] += tab[u, T_HITS] * (tab[u, T_DAMAGE] + _bonus(tab, u, vu))
                    hits[j] += tab[u, T_HITS]


@inline
def _apply_raw(b, n, utype, hp, shield, since, raw, hits, tab, k):
    """Raw damage and hits onto shields, then hit points less armor per hit (at least the minimum)."""
    min_damage = k[K_MIN_DAMAGE]
    for j in range(n):
        rj = raw[j]
        if rj > 0:
            absorbed = min(shield[b, j], rj)
            rest = rj - absorbed
            shield[b, j] = shield[b, j] - absorbed
            if rest > 0:
                hp_hits = np.ceil(hits[j] * rest / max(rj, 1e-9) - 1e-9)
                loss = max(rest - tab[utype[b, j], T_ARMOR] * hp_hits, min_damage * hp_hits)
                h = hp[b, j] - loss
                hp[b, j] = h if h > 0.0 else 0.0
            since[b, j] = 0.0


@inline
def _death_bursts(b, n, team, utype, pos, hp, shield, since, alive, fire, burst, burst_done, raw, hits, tab, k):  # noqa: C901
    """Banelings killed this tick (not by their own attack) burst where they die, as in SC2.

    Pass by pass: the banelings that died and have not burst yet hit every live ground
    opponent within their splash radius; banelings those bursts kill burst in the next pass.
    """
    for i in range(n):
        burst_done[i] = False
    while True:
        any_burst = False
        for i in range(n):
            burst[i] = (
                alive[i] and not fire[i] and not burst_done[i] and tab[utype[b, i], T_SUICIDE] > 0 and not hp[b, i] > 0
            )
            if burst[i]:
                any_burst = True
                burst_done[i] = True
        if not any_burst:
            return
        for j in range(n):
            raw[j] = 0.0
            hits[j] = 0.0
        for i in range(n):
            if not burst[i]:
                continue
            u = utype[b, i]
            ax, ay = pos[b, i, 0], pos[b, i, 1]
            size = tab[u, T_SPLASH_SIZE]
            for j in range(n):
                vu = utype[b, j]
                if team[j] != team[i] and hp[b, j] > 0 and tab[vu, T_AIR] == 0:
                    ex = pos[b, j, 0] - ax
                    ey = pos[b, j, 1] - ay
                    if math.sqrt(ex * ex + ey * ey) <= size:
                        raw[j] += tab[u, T_HITS] * (tab[u, T_DAMAGE] + _bonus(tab, u, vu))
                        hits[j] += tab[u, T_HITS]
        _apply_raw(b, n, utype, hp, shield, since, raw, hits, tab, k)


@inline
def _push_apart(b, n, pos, alive, ground, radius, terms, touched, live, compact):  # noqa: C901
    """Overlapping live ground units push each other apart (half the overlap each).

    Each pair is measured once: the term of ``(j, i)`` is minus that of ``(i, j)`` exactly
    (negated differences, the same distance and overlap). ``terms[c, i]`` is unit i's row of
    terms along axis c (zeros but for its pairs), summed as numpy sums it.
    """
    # the live ground units, in index order, as compact coordinates
    n_live = 0
    for i in range(n):
        touched[i] = False
        if alive[i] and ground[i]:
            live[n_live] = i
            compact[0, n_live] = pos[b, i, 0]
            compact[1, n_live] = pos[b, i, 1]
            compact[2, n_live] = radius[i]
            n_live += 1
    any_pair = False
    for a in range(n_live):
        xi, yi, ri = compact[0, a], compact[1, a], compact[2, a]
        for q in range(a + 1, n_live):
            overlap = ri + compact[2, q]
            ddx = compact[0, q] - xi
            if abs(ddx) >= overlap:  # then dist >= |ddx| >= overlap
                continue
            ddy = compact[1, q] - yi
            if abs(ddy) >= overlap:
                continue
            dist = math.sqrt(ddx * ddx + ddy * ddy)
            if dist < overlap:
                i, j = live[a], live[q]  # i < j
                if dist < 1e-3:  # coincident units separate along +-x by index (j > i here)
                    ddx = 1e-3
                    ddy = 0.0
                    dist = 1e-3
                push = overlap / dist - 1.0
                for u in (i, j):
                    if not touched[u]:
                        touched[u] = True
                        for c in range(n):
                            terms[0, u, c] = 0.0
                            terms[1, u, c] = 0.0
                tx, ty = ddx * push, ddy * push
                terms[0, i, j] = tx
                terms[1, i, j] = ty
                terms[0, j, i] = -tx
                terms[1, j, i] = -ty
                any_pair = True
    if not any_pair:
        return
    for i in range(n):
        if touched[i]:
            # every shift from the positions before the push; row i is not read after this
            terms[0, i, i] = _np_sum(terms[0, i], n) * 0.5
            terms[1, i, i] = _np_sum(terms[1, i], n) * 0.5
    for i in range(n):
        if touched[i]:
            pos[b, i, 0] = pos[b, i, 0] - terms[0, i, i]
            pos[b, i, 1] = pos[b, i, 1] - terms[1, i, i]


# ------------------------------------------------------------------------------------ scripted AI
@inline
def _scripted(b, n_units, team, utype, pos, hp, shield, goal, side, difficulty, tab, kind, direction, target):  # noqa: C901
    """The orders of the units of team ``side`` in battle ``b``: :func:`cmarl_envs.skirmish.ai.scripted_orders`.

    ``difficulty``: 0 easy, 1 normal, 2 hard.
    """
    inf = np.inf
    for i in range(n_units):
        if team[i] != side:
            kind[b, i] = STOP
            direction[b, i] = 0
            target[b, i] = 0
            continue
        ui = utype[b, i]
        alive_i = hp[b, i] > 0
        xi, yi = pos[b, i, 0], pos[b, i, 1]
        shoot, sight = tab[ui, T_SHOOT_RANGE], tab[ui, T_SIGHT]
        hits_air, medivac = tab[ui, T_HITS_AIR] > 0, tab[ui, T_HEALS] > 0
        in_range = False
        any_visible = False
        best, best_score = 0, inf
        nearest, nearest_dist = 0, inf
        any_patient = False
        most, most_missing = 0, -inf
        nearest_mate, nearest_mate_dist = 0, inf
        for j in range(n_units):
            uj = utype[b, j]
            alive_j = hp[b, j] > 0
            if team[j] != team[i]:
                if alive_i and alive_j and (hits_air or tab[uj, T_AIR] == 0):
                    ddx = pos[b, j, 0] - xi
                    ddy = pos[b, j, 1] - yi
                    dist = math.sqrt(ddx * ddx + ddy * ddy)
                    if not medivac and dist <= shoot:
                        in_range = True
                        score = hp[b, j] + shield[b, j] if difficulty == 2 else dist
                        if score < best_score:
                            best, best_score = j, score
                    if dist < sight:
                        any_visible = True
                        if dist < nearest_dist:
                            nearest, nearest_dist = j, dist
            elif medivac and j != i and alive_j and tab[uj, T_HEALS] == 0:
                any_patient = True
                ddx = pos[b, j, 0] - xi
                ddy = pos[b, j, 1] - yi
                dist = math.sqrt(ddx * ddx + ddy * ddy)
                if dist < sight:  # the most damaged patient in sight (first on ties), used if damaged
                    missing = _max_hp(tab, uj, team[j]) - hp[b, j]
                    if missing > most_missing:
                        most, most_missing = j, missing
                if dist < nearest_mate_dist:
                    nearest_mate, nearest_mate_dist = j, dist
        # walk toward the goal: the direction (N, S, E, W) most aligned with it
        hx = goal[b, 0] - xi
        hy = goal[b, 1] - yi
        d, v = 0, hx * 0.0 + hy
        if hx * 0.0 - hy > v:
            d, v = 1, hx * 0.0 - hy
        if hx + hy * 0.0 > v:
            d, v = 2, hx + hy * 0.0
        if -hx + hy * 0.0 > v:
            d, v = 3, -hx + hy * 0.0
        direction[b, i] = d
        if difficulty == 0:
            kind[b, i] = ATTACK if in_range else MOVE
        else:
            kind[b, i] = ATTACK if in_range or any_visible else MOVE
        target[b, i] = best if in_range else nearest
        if medivac:
            kind[b, i] = HEAL if any_patient else STOP
            target[b, i] = most if most_missing > 0 else nearest_mate


@inline
def _smacv2(b, n_units, team, utype, pos, hp, side, tab, held, kind, direction, target):  # noqa: C901
    """The orders of the units of team ``side`` under SMACv2's map script: :func:`cmarl_envs.skirmish.ai.smacv2_orders`.

    ``held`` ``[B, U]`` is each unit's attack target from the script (-1: idle), kept across steps.
    """
    inf = np.inf
    for i in range(n_units):
        kind[b, i] = STOP
        direction[b, i] = 0
        target[b, i] = 0
        if team[i] != side:
            continue
        ui = utype[b, i]
        if not hp[b, i] > 0 or tab[ui, T_HEALS] > 0:  # the dead, and medivacs (no attack order), stay idle
            held[b, i] = -1
            continue
        t = held[b, i]
        if t >= 0 and hp[b, t] > 0:  # an order is kept until its target dies
            kind[b, i] = ATTACK
            target[b, i] = t
            continue
        held[b, i] = -1
        xi, yi = pos[b, i, 0], pos[b, i, 1]
        hits_air = tab[ui, T_HITS_AIR] > 0
        shoot = tab[ui, T_SHOOT_RANGE]
        closest, closest_dist = -1, inf
        near, near_dist = -1, inf
        for j in range(n_units):
            if team[j] == side or not hp[b, j] > 0:
                continue
            ddx = pos[b, j, 0] - xi
            ddy = pos[b, j, 1] - yi
            dist = math.sqrt(ddx * ddx + ddy * ddy)
            ok = hits_air or tab[utype[b, j], T_AIR] == 0
            if dist < closest_dist:
                closest, closest_dist = j, dist
            if ok and dist <= shoot and dist < near_dist:
                near, near_dist = j, dist
        if closest < 0:
            continue
        if hits_air or tab[utype[b, closest], T_AIR] == 0:  # the script's order: the closest opponent anywhere
            held[b, i] = closest
            kind[b, i] = ATTACK
            target[b, i] = closest
        elif near >= 0:  # SC2 rejects the order on a flier it cannot hit; idle, it fires at what is in range
            kind[b, i] = ATTACK
            target[b, i] = near


# ------------------------------------------------------------------------------------- env step
@inline
def _enemy_total(b, n_allies, n_units, hp, shield, buf):
    """``(hp + shield)[b, n_allies:].sum()`` summed as numpy sums it."""
    m = n_units - n_allies
    for j in range(m):
        buf[j] = hp[b, n_allies + j] + shield[b, n_allies + j]
    return _np_sum(buf, m)


@jit
def env_step(team, utype, pos, hp, shield, cooldown, energy, since, actions, n_allies, goal, difficulty, held, ticks,
             max_reward, bonuses, tab, k, kind, direction, target, reward, won, over):  # fmt: skip
    """One env step of every battle: the scripted enemy's and the allies' orders, the ticks, the reward.

    ``actions`` ``[B, n_allies]`` (entity order); ``difficulty`` one of :data:`EASY` ..
    :data:`SMACV2`; ``held`` ``[B, U]`` the targets SMACv2's script holds (updated);
    ``bonuses`` ``(kill, win, return scale)``; writes ``kind``, ``direction``, ``target``
    (the orders) and ``reward``, ``won``, ``over``.
    """
    B, n_units = hp.shape
    m = n_units - n_allies
    buf = np.empty(max(m, 1))
    before = np.empty(B)
    before_alive = np.empty((B, max(m, 1)), np.bool_)
    for b in range(B):
        before[b] = _enemy_total(b, n_allies, n_units, hp, shield, buf)
        for j in range(m):
            before_alive[b, j] = hp[b, n_allies + j] > 0
        if difficulty == SMACV2:
            _smacv2(b, n_units, team, utype, pos, hp, 1, tab, held, kind, direction, target)
        else:
            _scripted(b, n_units, team, utype, pos, hp, shield, goal, 1, difficulty, tab, kind, direction, target)
        for i in range(n_allies):
            a = actions[b, i]
            medivac = tab[utype[b, i], T_HEALS] > 0
            if a >= N_MOVES:
                kind[b, i] = HEAL if medivac else ATTACK
            elif a >= 2:
                kind[b, i] = MOVE
            else:
                kind[b, i] = STOP
            direction[b, i] = min(max(a - 2, 0), 3)
            slot = a - N_MOVES
            t = slot if medivac else n_allies + slot
            target[b, i] = min(max(t, 0), n_units - 1)
    step_battles(team, utype, pos, hp, shield, cooldown, energy, since, kind, direction, target, ticks, tab, k)
    for b in range(B):
        after = _enemy_total(b, n_allies, n_units, hp, shield, buf)
        kills = 0
        for j in range(m):
            if before_alive[b, j] and not hp[b, n_allies + j] > 0:
                kills += 1
        allies_fight = False
        enemies_fight = False
        for i in range(n_units):
            if hp[b, i] > 0 and tab[utype[b, i], T_HEALS] == 0:
                if i < n_allies:
                    allies_fight = True
                else:
                    enemies_fight = True
        w = allies_fight and not enemies_fight
        x = before[b] - after + bonuses[0] * kills
        raw = (x if x > 0.0 else 0.0) + bonuses[1] * (1.0 if w else 0.0)
        reward[b] = raw / (max_reward[b] / bonuses[2])
        won[b] = w
        over[b] = not allies_fight or not enemies_fight


# ------------------------------------------------------------------ SMACv2's observation quirk
@inline
def _order_key(seed, t, a):
    """A pseudo-random uint64 key of agent ``a`` at step ``t`` of an episode (splitmix64's finaliser)."""
    z = np.uint64(seed) * np.uint64(0x9E3779B97F4A7C15)
    z = z + np.uint64(t) * np.uint64(0xD1B54A32D192ED03) + np.uint64(a) * np.uint64(0x8CB92BA72F3D8DD7)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@jit
def spot_enemies(team, utype, pos, hp, n_allies, rows, spotter, seeds, t, tab, cut):  # noqa: C901
    """SMACv2's enemy spotting for battles ``rows``: :func:`cmarl_envs.skirmish.spotting.spot_enemies`.

    ``spotter`` ``[B, m]`` the ally that spotted each enemy (-1: none), updated; ``seeds``,
    ``t`` ``[B]`` the episode's seed and step, which fix the agents' processing order;
    writes ``cut`` ``[B, n]``: agent ``a`` sees no enemy features before enemy ``cut[b, a]``.
    """
    n = n_allies
    m = hp.shape[1] - n
    key = np.empty(n, np.uint64)
    rank = np.empty(n, np.int64)
    for b in rows:
        for e in range(m):  # SMACv2's clean-up after a step: marks of dead spotters and dead enemies go
            s = spotter[b, e]
            if (s >= 0 and not hp[b, s] > 0) or not hp[b, n + e] > 0:
                spotter[b, e] = -1
        for a in range(n):
            key[a] = _order_key(seeds[b], t[b], a)
        for a in range(n):  # the agents' processing order (SMACv2 shuffles them per call)
            r = 0
            for c in range(n):
                if key[c] < key[a] or (key[c] == key[a] and c < a):
                    r += 1
            rank[a] = r
            cut[b, a] = 0
        for e in range(m):
            if spotter[b, e] >= 0:
                continue
            j = n + e
            first, who = n, -1
            for a in range(n):
                if hp[b, a] > 0:
                    ddx = pos[b, j, 0] - pos[b, a, 0]
                    ddy = pos[b, j, 1] - pos[b, a, 1]
                    if math.sqrt(ddx * ddx + ddy * ddy) < tab[utype[b, a], T_SIGHT] and rank[a] < first:
                        first, who = rank[a], a
            spotter[b, e] = who
            for a in range(n):  # processed before the first to see it: enemy e not spotted yet
                if hp[b, a] > 0 and rank[a] < first:
                    cut[b, a] = e + 1


# ------------------------------------------------------------------- observations, state, mask
@inline
def _seen_unit(o, c, j, uj, vis, me, sight, dist, rel_x, rel_y, health, shield_frac, shields, hk):
    """Unit ``j``'s slot at ``o[c + 1:]`` in an observation (its first entry, availability, is the caller's):
    distance, relative x and y, health, shield, type one-hot; zeros unless seen (``vis``) by a live agent (``me``)."""
    o[c + 1] = ((dist[j] / sight) * vis) * me
    o[c + 2] = ((rel_x[j] / sight) * vis) * me
    o[c + 3] = ((rel_y[j] / sight) * vis) * me
    o[c + 4] = (health[j] * vis) * me
    if shields:
        o[c + 5] = (shield_frac[j] * vis) * me
    slot = uj % 3
    for t in range(3):
        o[c + 4 + hk + t] = ((1.0 if t == slot else 0.0) * vis) * me


@jit
def observe(team, utype, pos, hp, shield, cooldown, energy, last_actions, agent_to_entity, n_allies, shields, cut,  # noqa: C901
            tab, k, obs, state, mask):  # fmt: skip
    """The env's observations ``[B, n, obs_dim]``, state ``[B, state_dim]`` (by agent name) and mask ``[B, n, A]``.

    The layouts of :class:`cmarl_envs.skirmish.env.SkirmishTask` (its docstring); ``shields`` 0 or 1;
    ``cut`` ``[B, n]``: agent ``i`` is shown no features of enemies before ``cut[b, i]`` (SMACv2's quirk; zeros: off).
    """
    B, n_units = hp.shape
    n = n_allies
    m = n_units - n
    map_size = k[K_MAP]
    f = 5 + shields + 3
    hk = 1 + shields
    n_actions = mask.shape[2]
    fa = 4 + hk - 1 + 3
    fe = 3 + hk - 1 + 3
    dist = np.empty(n_units)
    rel_x = np.empty(n_units)
    rel_y = np.empty(n_units)
    health = np.empty(n_units)
    shield_frac = np.empty(n_units)
    alive = np.empty(n_units, np.bool_)
    ally_rows = np.empty((n, fa))
    for b in range(B):
        for j in range(n_units):
            u = utype[b, j]
            alive[j] = hp[b, j] > 0
            health[j] = hp[b, j] / _max_hp(tab, u, team[j])
            shield_frac[j] = shield[b, j] / max(tab[u, T_SHIELD], 1.0)
        for i in range(n):
            ui = utype[b, i]
            me = 1.0 if alive[i] else 0.0
            xi, yi = pos[b, i, 0], pos[b, i, 1]
            sight = tab[ui, T_SIGHT]
            shoot = tab[ui, T_SHOOT_RANGE]
            medivac = tab[ui, T_HEALS] > 0
            hits_air = tab[ui, T_HITS_AIR] > 0
            for j in range(n_units):
                ddx = pos[b, j, 0] - xi
                ddy = pos[b, j, 1] - yi
                rel_x[j] = ddx
                rel_y[j] = ddy
                dist[j] = math.sqrt(ddx * ddx + ddy * ddy)
            # moves whose point 1 away lies on the map
            ok_n = xi >= 0 and xi <= map_size and yi + 1.0 >= 0 and yi + 1.0 <= map_size
            ok_s = xi >= 0 and xi <= map_size and yi + -1.0 >= 0 and yi + -1.0 <= map_size
            ok_e = xi + 1.0 >= 0 and xi + 1.0 <= map_size and yi >= 0 and yi <= map_size
            ok_w = xi + -1.0 >= 0 and xi + -1.0 <= map_size and yi >= 0 and yi <= map_size
            o = obs[b, i]
            o[0] = (1.0 if ok_n else 0.0) * me
            o[1] = (1.0 if ok_s else 0.0) * me
            o[2] = (1.0 if ok_e else 0.0) * me
            o[3] = (1.0 if ok_w else 0.0) * me
            mk = mask[b, i]
            for a in range(n_actions):
                mk[a] = 0
            mk[0] = 0 if alive[i] else 1
            mk[1] = 1 if alive[i] else 0
            mk[2] = 1 if ok_n and alive[i] else 0
            mk[3] = 1 if ok_s and alive[i] else 0
            mk[4] = 1 if ok_e and alive[i] else 0
            mk[5] = 1 if ok_w and alive[i] else 0
            # enemies
            for e in range(m):
                j = n + e
                uj = utype[b, j]
                both = alive[i] and alive[j]
                can = both and not medivac and (hits_air or tab[uj, T_AIR] == 0) and dist[j] <= shoot
                vis = 1.0 if (alive[i] and alive[j] and dist[j] < sight and e >= cut[b, i]) else 0.0
                c = 4 + e * f
                o[c] = ((1.0 if can else 0.0) * vis) * me
                _seen_unit(o, c, j, uj, vis, me, sight, dist, rel_x, rel_y, health, shield_frac, shields, hk)
                if can:
                    mk[N_MOVES + e] = 1
            # other allies, in entity order
            base = 4 + m * f
            for q in range(n - 1):
                j = q + (1 if q >= i else 0)
                uj = utype[b, j]
                vis = 1.0 if (alive[i] and alive[j] and dist[j] < sight) else 0.0
                c = base + q * f
                o[c] = (vis * vis) * me
                _seen_unit(o, c, j, uj, vis, me, sight, dist, rel_x, rel_y, health, shield_frac, shields, hk)
            # own
            c = base + (n - 1) * f
            o[c] = health[i] * me
            if shields:
                o[c + 1] = shield_frac[i] * me
            o[c + hk] = (xi / map_size) * me
            o[c + hk + 1] = (yi / map_size) * me
            slot = ui % 3
            for t in range(3):
                o[c + hk + 2 + t] = (1.0 if t == slot else 0.0) * me
            # heal slots: live non-medivac teammates in range of a live medivac
            if medivac and alive[i]:
                for j in range(n):
                    if j != i and alive[j] and tab[utype[b, j], T_HEALS] == 0 and dist[j] <= shoot:
                        mk[N_MOVES + j] = 1
            # this ally's state row, in entity order
            r = ally_rows[i]
            r[0] = health[i] * me
            if medivac:
                r[1] = (energy[b, i] / 200.0) * me
            else:
                r[1] = (cooldown[b, i] / max(tab[ui, T_COOLDOWN], 1e-9)) * me
            r[2] = ((xi - map_size / 2) / map_size) * me
            r[3] = ((yi - map_size / 2) / map_size) * me
            if shields:
                r[4] = shield_frac[i] * me
            for t in range(3):
                r[3 + hk + t] = (1.0 if t == slot else 0.0) * me
        # state: allies by agent name, enemies, last actions one-hot by agent name
        st = state[b]
        for a in range(n):
            r = ally_rows[agent_to_entity[b, a]]
            for c in range(fa):
                st[a * fa + c] = r[c]
        base = n * fa
        for e in range(m):
            j = n + e
            al = 1.0 if alive[j] else 0.0
            c = base + e * fe
            st[c] = health[j] * al
            st[c + 1] = ((pos[b, j, 0] - map_size / 2) / map_size) * al
            st[c + 2] = ((pos[b, j, 1] - map_size / 2) / map_size) * al
            if shields:
                st[c + 3] = shield_frac[j] * al
            slot = utype[b, j] % 3
            for t in range(3):
                st[c + 2 + hk + t] = (1.0 if t == slot else 0.0) * al
        base = n * fa + m * fe
        for a in range(n):
            act = last_actions[b, agent_to_entity[b, a]]
            for c in range(n_actions):
                st[base + a * n_actions + c] = 1.0 if c == act else 0.0
