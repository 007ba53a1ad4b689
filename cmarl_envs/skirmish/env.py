"""Skirmish: SMACv2-style unit-typed battles, Terran / Protoss / Zerg, on a numpy simulator.

## Description
A team of ``n_allies`` agents fights ``n_enemies`` enemy units driven by a built-in
scripted AI (:mod:`cmarl_envs.skirmish.ai`) on a 32 x 32 map. Unit types and start positions
change every episode as in SMACv2: ally types are drawn per race at 0.45/0.45/0.1, the enemy
mirrors them (extra enemies drawn the same way), and the teams start in the "reflect" or
"surrounded" layout with probability one half each. Unit statistics are StarCraft II's
(:mod:`cmarl_envs.skirmish.units`, ``docs/skirmish.md``). One step is 8 ticks of 1/16 s.

## Action Space
``Discrete(6 + max(n_allies, n_enemies))``: 0 no-op (only, and always, for the dead), 1 stop,
2-5 move north/south/east/west, then one attack slot per enemy; a medivac's slots heal
the ally of that index instead. The action mask (``infos[agent]["action_mask"]``) forbids
attacks out of range (centre distance above ``max(range, 2)``) or on the dead, air targets
for units that cannot hit air, and moves off the map; a forbidden action raises.

## Observation Space
SMACv2's layout, ``Box(-inf, inf, (obs_dim,), float32)``, all zeros for a dead agent:

| block | per entry | entries |
|---|---|---|
| move | feasible N, S, E, W | 4 |
| enemies | can attack, dist/sight, dx/sight, dy/sight, health, [shield], 3 type bits | n_enemies |
| other allies | visible, dist/sight, dx/sight, dy/sight, health, [shield], 3 type bits | n_allies - 1 |
| own | health, [shield], x/32, y/32, 3 type bits | 1 |

Shield columns exist in Protoss scenarios only. Units out of sight (centre distance not
below the observer's sight range) or dead are zeros. Other allies are listed in entity
order, so an agent's observation depends on the body it controls, not on the names.
Sizes: 5v5 92 (Protoss) / 82; 5v6 101 / 90; 10v10 182 / 162; 10v11 191 / 170.

## State
Per ally, in agent-name order: health, cooldown fraction (energy/200 for a medivac),
(x - 16)/32, (y - 16)/32, [shield], 3 type bits; per enemy: health, (x - 16)/32, (y - 16)/32,
[shield], 3 type bits; then every agent's last action, one-hot. Sizes: 5v5 130 / 120,
5v6 148 / 137, 10v10 310 / 290, 10v11 327 / 306.

## Rewards
SMACv2's shaped team reward: ``max(0, enemy health + shield lost + 10 per enemy killed)``,
plus 200 on a win, divided by ``max_reward / 20`` with ``max_reward = 10 n_enemies + 200 +
sum of the enemies' health + shield`` (this episode's enemies), so a perfect episode
returns 20.

## Starting State
Units at full health and shields, cooldowns ready, medivacs with 50 energy, at the
positions of ``layout`` and ``layout_seed``.

## Episode End
Terminated when a side has no unit left other than medivacs (a win when the enemy has
none and the allies do); truncated after ``max_cycles`` (default 200) steps.
``episode`` statistics: ``battle_won``, ``allies_left``, ``enemies_left``, return, length.

## Context
| feature | default | train | test |
|---|---|---|---|
| ally_type (per ally) | race's slot 0 | the race's 3 types, 0.45/0.45/0.1 | the other races' 6 types, uniform |
| enemy_type (per enemy) | race's slot 0 | mirrors ally_type, extras as above | the same, test types |
| layout | 0 | 0 reflect, 1 surrounded, p = 1/2 | 2 corners, 3 flanks, p = 1/2 |
| layout_seed | 0 | [0, 2^30 - 1] | [2^30, 2^31 - 1] |

Types are global indices: 0 marine, 1 marauder, 2 medivac, 3 stalker, 4 zealot, 5 colossus,
6 zergling, 7 hydralisk, 8 baneling. ``layout_seed`` fixes the start positions.

## Arguments
``scenario`` (one of the twelve ``{terran,protoss,zerg}_{5_vs_5,5_vs_6,10_vs_10,10_vs_11}``,
default ``"protoss_5_vs_5"``), ``race``, ``n_allies``, ``n_enemies`` (override the
scenario), ``difficulty`` (``"easy"``, ``"normal"``, ``"hard"``), and every argument of
:class:`~cmarl_envs.core.base.CMARLParallelEnv`. ``continuous_actions=True`` is rejected.

## Version History
* v0: initial release.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.core.base import CMARLParallelEnv
from cmarl_envs.core.context import ContextFeature
from cmarl_envs.core.task import BatchedTask
from cmarl_envs.skirmish import ai, scenarios, sim
from cmarl_envs.skirmish.scenarios import LAYOUT_SEED_MAX, LAYOUT_SEED_TRAIN, MAP_SIZE, SCENARIOS, Scenario
from cmarl_envs.skirmish.sim import COOLDOWN, HEALS, HP, SHIELD, SIGHT, Battle
from cmarl_envs.skirmish.units import RACES, UNIT_TYPES

KILL_BONUS = 10.0
WIN_BONUS = 200.0
RETURN_SCALE = 20.0
N_MOVES = 6  # no-op, stop, N, S, E, W


def context_features(sc: Scenario) -> tuple[ContextFeature, ...]:
    """The skirmish context features of scenario ``sc``."""
    lo = 3 * RACES.index(sc.race)
    kind = dict(low=0, high=len(UNIT_TYPES) - 1, train=(lo, lo + 2), integer=True, unit="type index")
    return (
        ContextFeature("ally_type", lo, size=sc.n_allies, description="type of each ally unit", **kind),
        ContextFeature("enemy_type", lo, size=sc.n_enemies, description="type of each enemy unit", **kind),
        ContextFeature(
            "layout", 0, 0, 3, (0, 1), integer=True, description="0 reflect, 1 surrounded, 2 corners, 3 flanks"
        ),
        ContextFeature(
            "layout_seed", 0, 0, LAYOUT_SEED_MAX, (0, LAYOUT_SEED_TRAIN), integer=True, description="start positions"
        ),
    )


def resolve_scenario(scenario: str, race: str | None, n_allies: int | None, n_enemies: int | None) -> Scenario:
    """The scenario named ``scenario`` with any of its race and sizes overridden."""
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario={scenario!r}: expected one of {list(SCENARIOS)}")
    base = SCENARIOS[scenario]
    sc = Scenario(
        base.race if race is None else race,
        base.n_allies if n_allies is None else int(n_allies),
        base.n_enemies if n_enemies is None else int(n_enemies),
    )
    if sc.race not in RACES:
        raise ValueError(f"race={race!r}: expected one of {RACES}")
    if sc.n_allies < 2 or sc.n_enemies < 1:
        raise ValueError(f"n_allies={sc.n_allies}, n_enemies={sc.n_enemies}: expected n_allies >= 2, n_enemies >= 1")
    return sc


class _Geometry:
    """What one battle state's getters share: ``rel``, ``dist``, ``alive``, ``can_attack``."""

    def __init__(self, bt: Battle, key: Any) -> None:
        self.key = key
        self.rel, self.dist = bt.distances()
        self.alive = bt.alive
        self.both_alive = self.alive[:, :, None] & self.alive[:, None, :]
        self.can_attack = ai.can_attack(bt, self.dist, self.both_alive)


class _Static:
    """Per-episode lookups of the unit types: maxima, sight ranges, type bits."""

    def __init__(self, ut: NDArray[np.int64], n: int, eye3: NDArray[np.float64]) -> None:
        self.key = ut.tobytes()
        self.max_hp = HP[ut]
        self.max_shield = np.maximum(SHIELD[ut], 1.0)
        self.bits = eye3[ut % 3]
        self.sight = SIGHT[ut[:, :n]][:, :, None]
        self.heals = HEALS[ut[:, :n]]
        self.any_heals = bool(self.heals.any())
        self.cooldown_div = np.maximum(COOLDOWN[ut[:, :n]], 1e-9)


class SkirmishTask(BatchedTask):
    """B skirmish battles on :mod:`cmarl_envs.skirmish.sim`."""

    name = "skirmish"
    default_max_cycles = 200
    render_fps = 4

    def __init__(
        self,
        num_envs: int,
        scenario: str = "protoss_5_vs_5",
        race: str | None = None,
        n_allies: int | None = None,
        n_enemies: int | None = None,
        difficulty: str = "normal",
        continuous_actions: bool = False,
    ) -> None:
        super().__init__(num_envs)
        if continuous_actions:
            raise ValueError("skirmish has discrete actions only: continuous_actions=True is not supported")
        if difficulty not in ai.DIFFICULTIES:
            raise ValueError(f"difficulty={difficulty!r}: expected one of {ai.DIFFICULTIES}")
        self.scenario = sc = resolve_scenario(scenario, race, n_allies, n_enemies)
        self.difficulty = difficulty
        self.n_agents = self.n_allies = n = sc.n_allies
        self.n_enemies = m = sc.n_enemies
        self.n_actions = N_MOVES + max(n, m)
        self.shields = sc.race == "protoss"
        f = 5 + self.shields + 3  # per other unit in the observation
        self.obs_dim = 4 + (m + n - 1) * f + (3 + self.shields + 3)
        self.state_dim = n * (4 + self.shields + 3) + m * (3 + self.shields + 3) + n * self.n_actions
        self.features = context_features(sc)
        self.battle = Battle.empty(num_envs, n, m)
        self.goal = np.zeros((num_envs, 2))
        self.max_reward = np.ones(num_envs)
        self.last_actions = np.zeros((num_envs, n), np.int64)
        self._reward = np.zeros(num_envs)
        self._won = np.zeros(num_envs, bool)
        self._over = np.zeros(num_envs, bool)
        # other_allies[i, k]: the k-th other ally of ally i, in entity order.
        k = np.arange(n - 1)[None, :]
        self._others = k + (k >= np.arange(n)[:, None])
        self._geo: _Geometry | None = None
        self._mask: tuple[Any, NDArray[np.int8]] | None = None
        self._eye3 = np.eye(3)
        self._rows_n = np.arange(n)[:, None]
        self._static_cache: _Static | None = None
        self._eye_actions = np.eye(self.n_actions)

    # ------------------------------------------------------------------ context
    def sample_context(self, rng: np.random.Generator, distribution: str, partial: dict[str, Any]) -> dict[str, Any]:
        """Draw the features ``partial`` leaves out with SMACv2's generators."""
        allies = partial.get("ally_type")
        ally_types, enemy_types = scenarios.draw_types(rng, self.scenario, distribution, allies)
        if distribution == "train":
            layout = scenarios.SURROUNDED if rng.uniform() > 0.5 else scenarios.REFLECT
            seed = int(rng.integers(0, LAYOUT_SEED_TRAIN + 1))
        else:
            layout = scenarios.CORNERS if rng.uniform() > 0.5 else scenarios.FLANKS
            seed = int(rng.integers(LAYOUT_SEED_TRAIN + 1, LAYOUT_SEED_MAX + 1))
        return {"ally_type": ally_types, "enemy_type": enemy_types, "layout": layout, "layout_seed": seed}

    def reset_envs(self, env_ids: NDArray[np.int64], contexts: list[dict[str, Any]]) -> None:
        n, m, bt = self.n_allies, self.n_enemies, self.battle
        for b, ctx in zip(env_ids, contexts):
            types = np.array([*ctx["ally_type"], *ctx["enemy_type"]], np.int64)
            ally_pos, enemy_pos = scenarios.start_positions(ctx["layout"], ctx["layout_seed"], n, m)
            bt.place(int(b), types, np.concatenate([ally_pos, enemy_pos]))
            self.goal[b] = ally_pos.mean(0)
            enemy = types[n:]
            self.max_reward[b] = KILL_BONUS * m + WIN_BONUS + (HP[enemy] + SHIELD[enemy]).sum()
        self.last_actions[env_ids] = 0
        self._reward[env_ids] = 0.0
        self._won[env_ids] = False
        self._over[env_ids] = False

    # --------------------------------------------------------------------- step
    def orders(self, actions: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
        """``(kind, direction, target)`` of every unit: the allies' actions, the enemy AI's."""
        n, bt = self.n_allies, self.battle
        g = self._geometry()
        kind, direction, target = ai.scripted_orders(bt, 1, self.difficulty, self.goal, g.dist, g.can_attack)
        a = actions.astype(np.int64)
        medivac = HEALS[bt.utype[:, :n]]
        slot = a - N_MOVES
        kind[:, :n] = np.where(
            a >= N_MOVES, np.where(medivac, sim.HEAL, sim.ATTACK), np.where(a >= 2, sim.MOVE, sim.STOP)
        )
        direction[:, :n] = np.minimum(np.maximum(a - 2, 0), 3)
        target[:, :n] = np.minimum(np.maximum(np.where(medivac, slot, n + slot), 0), n + self.n_enemies - 1)
        return kind, direction, target

    def step(self, actions: NDArray[Any]) -> None:
        n, bt = self.n_allies, self.battle
        before_alive = bt.alive[:, n:]
        before = (bt.hp + bt.shield)[:, n:].sum(1)
        sim.step(bt, *self.orders(actions))
        after = (bt.hp + bt.shield)[:, n:].sum(1)
        kills = (before_alive & ~bt.alive[:, n:]).sum(1)
        allies_out, enemies_out = self._wiped_out()
        won = enemies_out & ~allies_out
        raw = np.maximum(0.0, before - after + KILL_BONUS * kills) + WIN_BONUS * won
        self._reward = raw / (self.max_reward / RETURN_SCALE)
        self._won, self._over = won, allies_out | enemies_out
        self.last_actions = actions.astype(np.int64)

    def _wiped_out(self) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """Whether each side has no unit left but medivacs."""
        n, bt = self.n_allies, self.battle
        fighting = bt.alive & ~HEALS[bt.utype]
        return ~fighting[:, :n].any(1), ~fighting[:, n:].any(1)

    # ----------------------------------------------------------------- getters
    def _geometry(self) -> _Geometry:
        """Distances, who is alive and who may attack whom, computed once per battle state."""
        bt = self.battle
        key = (bt.hp.tobytes(), bt.pos.tobytes(), bt.utype.tobytes())
        g = self._geo
        if g is None or g.key != key:
            g = self._geo = _Geometry(bt, key)
        return g

    def _unit_features(self) -> NDArray[np.float64]:
        """``[B, U, 1 + shield + 3]`` health, [shield], type bits of every unit."""
        bt = self.battle
        cols = [(bt.hp / HP[bt.utype])[..., None]]
        if self.shields:
            cols.append((bt.shield / np.maximum(SHIELD[bt.utype], 1.0))[..., None])
        cols.append(self._eye3[bt.utype % 3])
        return np.concatenate(cols, axis=-1)

    def _move_ok(self) -> NDArray[np.bool_]:
        """``[B, n, 4]`` moves N/S/E/W whose point 1 unit away lies on the map."""
        p = self.battle.pos[:, : self.n_allies, None, :] + sim.DIRECTIONS[None, None]
        return ((p >= 0) & (p <= MAP_SIZE)).all(-1)

    def _static(self) -> _Static:
        """Per-episode lookups of the unit types (rebuilt when the types change)."""
        ut = self.battle.utype
        st = self._static_cache
        if st is None or st.key != ut.tobytes():
            st = self._static_cache = _Static(ut, self.n_allies, self._eye3)
        return st

    def observations(self) -> NDArray[np.float32]:
        n, m, bt = self.n_allies, self.n_enemies, self.battle
        g = self._geometry()
        st = self._static()
        rel, dist, alive = g.rel, g.dist, g.alive
        me = alive[:, :n]
        sight = st.sight  # [B, n, 1]
        B = bt.hp.shape[0]
        k = 1 + self.shields  # health columns
        f = 5 + self.shields + 3
        hp = bt.hp / st.max_hp
        out = np.empty((B, n, self.obs_dim))
        out[..., :4] = self._move_ok()

        # enemies [B, n, m, f]
        E = out[:, :, 4 : 4 + m * f].reshape(B, n, m, f)
        d_e, r_e = dist[:, :n, n:], rel[:, :n, n:]
        vis_e = me[..., None] & alive[:, None, n:] & (d_e < sight)
        E[..., 0] = g.can_attack[:, :n, n:]
        np.divide(d_e, sight, out=E[..., 1])
        np.divide(r_e, sight[..., None], out=E[..., 2:4])
        E[..., 4] = hp[:, None, n:]
        if self.shields:
            shield = bt.shield / st.max_shield
            E[..., 5] = shield[:, None, n:]
        E[..., 4 + k :] = st.bits[:, None, n:]
        E *= vis_e[..., None]
        # other allies [B, n, n - 1, f]
        o = 4 + m * f
        A = out[:, :, o : o + (n - 1) * f].reshape(B, n, n - 1, f)
        rows, others = self._rows_n, self._others
        d_a, r_a = dist[:, rows, others], rel[:, rows, others]
        vis_a = me[..., None] & alive[:, others] & (d_a < sight)
        A[..., 0] = vis_a
        np.divide(d_a, sight, out=A[..., 1])
        np.divide(r_a, sight[..., None], out=A[..., 2:4])
        A[..., 4] = hp[:, others]
        if self.shields:
            A[..., 5] = shield[:, others]
        A[..., 4 + k :] = st.bits[:, others]
        A *= vis_a[..., None]
        # own
        own = out[..., o + (n - 1) * f :]
        own[..., 0] = hp[:, :n]
        if self.shields:
            own[..., 1] = shield[:, :n]
        np.divide(bt.pos[:, :n], MAP_SIZE, out=own[..., k : k + 2])
        own[..., k + 2 :] = st.bits[:, :n]
        out *= me[..., None]
        return out.astype(np.float32)

    def state(self, observations: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
        n, m, bt = self.n_allies, self.n_enemies, self.battle
        B = bt.hp.shape[0]
        st = self._static()
        k = 1 + self.shields
        alive = self._geometry().alive[..., None]
        hp = bt.hp / st.max_hp
        centred = (bt.pos - MAP_SIZE / 2) / MAP_SIZE
        # allies [B, n, 4 + shield + 3], in entity order, then by agent name
        fa = 4 + k - 1 + 3
        allies = np.empty((B, n, fa))
        allies[..., 0] = hp[:, :n]
        cool = bt.cooldown[:, :n] / st.cooldown_div
        if st.any_heals:
            cool = np.where(st.heals, bt.energy[:, :n] / 200.0, cool)
        allies[..., 1] = cool
        allies[..., 2:4] = centred[:, :n]
        if self.shields:
            shield = bt.shield / st.max_shield
            allies[..., 4] = shield[:, :n]
        allies[..., 3 + k :] = st.bits[:, :n]
        allies *= alive[:, :n]
        out = np.empty((B, self.state_dim))
        out[:, : n * fa] = self.by_agent(allies).reshape(B, -1)
        fe = 3 + k - 1 + 3
        enemies = out[:, n * fa : n * fa + m * fe].reshape(B, m, fe)
        enemies[..., 0] = hp[:, n:]
        enemies[..., 1:3] = centred[:, n:]
        if self.shields:
            enemies[..., 3] = shield[:, n:]
        enemies[..., 2 + k :] = st.bits[:, n:]
        enemies *= alive[:, n:]
        out[:, n * fa + m * fe :] = self._eye_actions[self.by_agent(self.last_actions)].reshape(B, -1)
        return out.astype(np.float32)

    def action_mask(self) -> NDArray[np.int8]:
        n, m, bt = self.n_allies, self.n_enemies, self.battle
        g = self._geometry()
        if self._mask is not None and self._mask[0] is g:
            return self._mask[1].copy()
        me = g.alive[:, :n]
        mask = np.zeros((bt.hp.shape[0], n, self.n_actions), bool)
        mask[..., 0] = ~me
        mask[..., 1] = me
        mask[..., 2:6] = self._move_ok() & me[..., None]
        mask[..., N_MOVES : N_MOVES + m] = g.can_attack[:, :n, n:]
        if ai.pairs(bt).has_heals:
            mask[..., N_MOVES : N_MOVES + n] |= ai.can_heal(bt, g.dist, g.both_alive)[:, :n, :n]
        out = mask.astype(np.int8)
        self._mask = (g, out)
        return out.copy()

    def team_reward(self) -> NDArray[np.float64]:
        return self._reward

    def terminated(self) -> NDArray[np.bool_]:
        return self._over

    def episode_stats(self, b: int) -> dict[str, Any]:
        n, alive = self.n_allies, self.battle.alive[b]
        return {
            "battle_won": bool(self._won[b]),
            "allies_left": int(alive[:n].sum()),
            "enemies_left": int(alive[n:].sum()),
        }

    def heuristic_policy(self) -> NDArray[np.int64]:
        """``[B, n]`` focus-fire actions (entity order) for the current state."""
        return ai.focus_fire_actions(self.battle, self.n_allies, self.action_mask())

    def render(self, b: int, labels: list[str]) -> NDArray[np.uint8]:
        from cmarl_envs.skirmish.draw import draw_battle

        return draw_battle(self.battle, b, self.n_allies, labels)


class SkirmishEnv(CMARLParallelEnv):
    __doc__ = __doc__
    task_class = SkirmishTask
    metadata = {"render_modes": ["rgb_array"], "name": "skirmish_v0", "render_fps": 4}

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.metadata = {**self.metadata, "name": f"{self.task.scenario.name}_v0"}
