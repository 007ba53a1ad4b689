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
        kind, direction, target = ai.scripted_orders(bt, 1, self.difficulty, self.goal)
        a = actions.astype(np.int64)
        medivac = HEALS[bt.utype[:, :n]]
        slot = a - N_MOVES
        kind[:, :n] = np.select([a >= N_MOVES, a >= 2], [np.where(medivac, sim.HEAL, sim.ATTACK), sim.MOVE], sim.STOP)
        direction[:, :n] = np.clip(a - 2, 0, 3)
        target[:, :n] = np.where(medivac, slot, n + slot).clip(0, n + self.n_enemies - 1)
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
    def _unit_features(self) -> NDArray[np.float64]:
        """``[B, U, 1 + shield + 3]`` health, [shield], type bits of every unit."""
        bt = self.battle
        cols = [(bt.hp / HP[bt.utype])[..., None]]
        if self.shields:
            cols.append((bt.shield / np.maximum(SHIELD[bt.utype], 1.0))[..., None])
        cols.append(np.eye(3)[bt.utype % 3])
        return np.concatenate(cols, axis=-1)

    def _move_ok(self) -> NDArray[np.bool_]:
        """``[B, n, 4]`` moves N/S/E/W whose point 1 unit away lies on the map."""
        p = self.battle.pos[:, : self.n_allies, None, :] + sim.DIRECTIONS[None, None]
        return ((p >= 0) & (p <= MAP_SIZE)).all(-1)

    def observations(self) -> NDArray[np.float32]:
        n, bt = self.n_allies, self.battle
        rel, dist = bt.distances()
        alive = bt.alive
        me = alive[:, :n]
        sight = SIGHT[bt.utype[:, :n]][:, :, None]  # [B, n, 1]
        units = self._unit_features()
        can = ai.can_attack(bt, dist)[:, :n, n:]

        # enemies [B, n, m, f]
        d_e, r_e = dist[:, :n, n:], rel[:, :n, n:]
        vis_e = me[..., None] & alive[:, None, n:] & (d_e < sight)
        enemies = (
            np.concatenate(
                [
                    can[..., None],
                    (d_e / sight)[..., None],
                    r_e / sight[..., None],
                    np.broadcast_to(units[:, None, n:], (*d_e.shape, units.shape[-1])),
                ],
                axis=-1,
            )
            * vis_e[..., None]
        )
        # other allies [B, n, n - 1, f]
        rows = np.arange(n)[:, None]
        d_a, r_a = dist[:, rows, self._others], rel[:, rows, self._others]
        vis_a = me[..., None] & alive[:, self._others] & (d_a < sight)
        allies = (
            np.concatenate(
                [vis_a[..., None], (d_a / sight)[..., None], r_a / sight[..., None], units[:, self._others]], axis=-1
            )
            * vis_a[..., None]
        )
        own = units[:, :n]
        own = np.concatenate([own[..., :-3], bt.pos[:, :n] / MAP_SIZE, own[..., -3:]], axis=-1)
        B = bt.hp.shape[0]
        obs = (
            np.concatenate([self._move_ok(), enemies.reshape(B, n, -1), allies.reshape(B, n, -1), own], axis=-1)
            * me[..., None]
        )
        return obs.astype(np.float32)

    def state(self, observations: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
        n, bt = self.n_allies, self.battle
        B = bt.hp.shape[0]
        units = self._unit_features()
        ut = bt.utype
        cool = np.where(HEALS[ut], bt.energy / 200.0, bt.cooldown / np.maximum(COOLDOWN[ut], 1e-9))
        centred = (bt.pos - MAP_SIZE / 2) / MAP_SIZE
        alive = bt.alive[..., None]
        allies = np.concatenate([units[:, :n, :1], cool[:, :n, None], centred[:, :n], units[:, :n, 1:]], -1)
        allies = self.by_agent(allies * alive[:, :n])
        enemies = np.concatenate([units[:, n:, :1], centred[:, n:], units[:, n:, 1:]], -1) * alive[:, n:]
        last = np.eye(self.n_actions)[self.by_agent(self.last_actions)]
        return np.concatenate([allies.reshape(B, -1), enemies.reshape(B, -1), last.reshape(B, -1)], 1).astype(
            np.float32
        )

    def action_mask(self) -> NDArray[np.int8]:
        n, m, bt = self.n_allies, self.n_enemies, self.battle
        dist = bt.dist()
        me = bt.alive[:, :n]
        mask = np.zeros((bt.hp.shape[0], n, self.n_actions), bool)
        mask[..., 0] = ~me
        mask[..., 1] = me
        mask[..., 2:6] = self._move_ok() & me[..., None]
        mask[..., N_MOVES : N_MOVES + m] = ai.can_attack(bt, dist)[:, :n, n:]
        mask[..., N_MOVES : N_MOVES + n] |= ai.can_heal(bt, dist)[:, :n, :n]
        return mask.astype(np.int8)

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
