"""Skirmish: SMACv2-style unit-typed battles, Terran / Protoss / Zerg, on a compiled simulator.

## Description
A team of ``n_allies`` agents fights ``n_enemies`` enemy units driven by a built-in
scripted AI (:mod:`cmarl_envs.skirmish.ai`; by default SMACv2's map script: each idle enemy
attacks the closest agent anywhere and keeps that target until it dies) on a 32 x 32 map.
Unit types and start positions change every episode as in SMACv2: ally types are drawn per
race at 0.45/0.45/0.1, the enemy mirrors them (extra enemies drawn the same way), and the
teams start in the "reflect" or "surrounded" layout with probability one half each. Unit
statistics are StarCraft II's, the agents' units SMACv2's map copies
(:mod:`cmarl_envs.skirmish.units`, ``docs/skirmish.md``). One step is SMACv2's 8 game loops,
8 / 22.4 = 0.357 s at "Faster" speed (8 ticks of one game loop).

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
below the observer's sight range) or dead are zeros. With ``smacv2_observation_quirk=True``
an agent also loses the features of the enemies before one not yet spotted by any agent,
as SMACv2's observation builder does (:mod:`cmarl_envs.skirmish.spotting`). Other allies
are listed in entity order, so an agent's observation depends on the body it controls,
not on the names.
Sizes: 5v5 92 (Protoss) / 82; 5v6 101 / 90; 10v10 182 / 162; 10v11 191 / 170.

**Dead agents stay in the episode** (SMAC's and SMACv2's convention): an agent whose unit
dies keeps its name in ``env.agents`` until the episode ends, its observation is all zeros
from then on, its only legal action is the no-op (0), and it receives the team reward.
PettingZoo's ``api_test`` warns about an all-zero observation; that is this convention.

## State
Per ally, in agent-name order: health, cooldown fraction (energy/200 for a medivac),
(x - 16)/32, (y - 16)/32, [shield], 3 type bits; per enemy: health, (x - 16)/32, (y - 16)/32,
[shield], 3 type bits; then every agent's last action, one-hot. Sizes: 5v5 130 / 120,
5v6 142 / 131, 10v10 310 / 290, 10v11 327 / 306.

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
none and the allies do); truncated after ``max_cycles`` (default 200) steps, 71 s of game
time. (SMACv2 reports its time limit as a termination; a truncation is the right signal for
bootstrapping, see ``docs/skirmish.md``.)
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
scenario), ``difficulty`` (the enemy AI: ``"smacv2"``, the default, SMACv2's map script;
``"easy"``, ``"normal"``, ``"hard"``, the heuristics, ``"normal"`` being the first release's
enemy), ``step_seconds`` (seconds of game time per step, default 8 / 22.4; 0.5 is the first
release's clock, SMAX's), ``smacv2_observation_quirk`` (default ``False``), and every
argument of :class:`~cmarl_envs.core.base.CMARLParallelEnv`. ``continuous_actions=True`` is
rejected.

## Version History
* v0: initial release. Revised in place (issue 16): heals no longer revive units killed in
  the same tick; SMACv2's enemy script, clock (0.357 s a step, shield regeneration in game
  time), the agents' hydralisk (80 health) and medivac (speed 3.85), Zerg regeneration and
  banelings bursting when killed are the defaults; the first release's enemy and clock
  remain as ``difficulty="normal"`` and ``step_seconds=0.5``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.core.base import CMARLParallelEnv
from cmarl_envs.core.checks import check_bool, check_choice, check_optional_int, is_real, shown
from cmarl_envs.core.context import ContextFeature
from cmarl_envs.core.memory import array_bytes_per_env, check_fits
from cmarl_envs.core.task import BatchedTask
from cmarl_envs.skirmish import _kernel, ai, scenarios, sim
from cmarl_envs.skirmish.scenarios import LAYOUT_SEED_MAX, LAYOUT_SEED_TRAIN, SCENARIOS, Scenario
from cmarl_envs.skirmish.sim import HP, SHIELD, Battle
from cmarl_envs.skirmish.units import RACES, UNIT_TYPES

KILL_BONUS = 10.0
WIN_BONUS = 200.0
RETURN_SCALE = 20.0
N_MOVES = 6  # no-op, stop, N, S, E, W
#: bytes of one battle besides its observations, state and masks, and per pair of units (the
#: kernel's distances), from batches of 5v5 to 400v400, rounded down (:mod:`cmarl_envs.core.memory`).
BATTLE_BYTES, PAIR_BYTES = 5_000, 8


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
    base = SCENARIOS[check_choice("scenario", scenario, SCENARIOS)]
    n_allies, n_enemies = check_optional_int("n_allies", n_allies), check_optional_int("n_enemies", n_enemies)
    sc = Scenario(
        base.race if race is None else check_choice("race", race, RACES),
        base.n_allies if n_allies is None else n_allies,
        base.n_enemies if n_enemies is None else n_enemies,
    )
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
        difficulty: str = "smacv2",
        step_seconds: float = sim.STEP_SECONDS,
        smacv2_observation_quirk: bool = False,
        continuous_actions: bool = False,
    ) -> None:
        super().__init__(num_envs)
        if check_bool("continuous_actions", continuous_actions):
            raise ValueError("skirmish has discrete actions only: continuous_actions=True is not supported")
        check_choice("difficulty", difficulty, ai.DIFFICULTIES)
        expected = "step_seconds must be a positive finite number of seconds"
        if not is_real(step_seconds):  # numpy floats and integers count; bools and strings do not
            raise TypeError(f"{expected}, got {shown(step_seconds)} ({type(step_seconds).__name__})")
        if not 0.0 < float(step_seconds) < float("inf"):
            raise ValueError(f"{expected}, got {float(step_seconds)}")
        if not isinstance(smacv2_observation_quirk, (bool, np.bool_)):
            raise ValueError(f"smacv2_observation_quirk={smacv2_observation_quirk!r}: expected True or False")
        self.scenario = sc = resolve_scenario(scenario, race, n_allies, n_enemies)
        self.difficulty = difficulty
        self.step_seconds = float(step_seconds)
        self.dt = self.step_seconds / sim.TICKS_PER_STEP
        self.quirk = bool(smacv2_observation_quirk)
        self.n_agents = self.n_allies = n = sc.n_allies
        self.n_enemies = m = sc.n_enemies
        self.n_actions = N_MOVES + max(n, m)
        self.shields = sc.race == "protoss"
        f = 5 + self.shields + 3  # per other unit in the observation
        self.obs_dim = 4 + (m + n - 1) * f + (3 + self.shields + 3)
        self.state_dim = n * (4 + self.shields + 3) + m * (3 + self.shields + 3) + n * self.n_actions
        self.features = context_features(sc)
        # Before the arrays: numpy's bare MemoryError would not say which size is too big.
        arrays = array_bytes_per_env(n, self.obs_dim, self.state_dim, self.n_actions)
        self.bytes_per_env = arrays + BATTLE_BYTES + PAIR_BYTES * (n + m) ** 2
        check_fits(num_envs, self.bytes_per_env, f"n_allies={n}, n_enemies={m}")
        self.battle = Battle.empty(num_envs, n, m)
        self.goal = np.zeros((num_envs, 2))
        self.max_reward = np.ones(num_envs)
        self.last_actions = np.zeros((num_envs, n), np.int64)
        self._reward = np.zeros(num_envs)
        self._won = np.zeros(num_envs, bool)
        self._over = np.zeros(num_envs, bool)
        self.agent_to_entity = np.tile(np.arange(n), (num_envs, 1))  # until an engine binds its own
        self._difficulty = ai.DIFFICULTY_CODES[difficulty]
        self._constants = sim.CONSTANTS if self.dt == sim.DT else sim.constants(self.dt)
        self.held = np.full((num_envs, n + m), -1, np.int64)  # the enemy's targets under SMACv2's script
        self.spotter = np.full((num_envs, m), -1, np.int64)  # SMACv2's spotting (the quirk)
        self.cut = np.zeros((num_envs, n), np.int64)  # enemies hidden by the quirk: those before cut
        self.seeds = np.zeros(num_envs, np.int64)
        self.t = np.zeros(num_envs, np.int64)  # steps since reset
        self._bonuses = np.array([KILL_BONUS, WIN_BONUS, RETURN_SCALE])
        self._orders = tuple(np.zeros((num_envs, n + m), np.int64) for _ in range(3))
        self._views: tuple[Any, ...] | None = None
        self._all_rows = np.arange(num_envs, dtype=np.int64)
        self._drawer: Any = None  # the frame drawer, made by the first render()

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
            self.seeds[b] = int(ctx["layout_seed"])
        self.last_actions[env_ids] = 0
        self._reward[env_ids] = 0.0
        self._won[env_ids] = False
        self._over[env_ids] = False
        self.held[env_ids] = -1
        self.spotter[env_ids] = -1
        self.cut[env_ids] = 0
        self.t[env_ids] = 0
        if self.quirk:
            self.spot(np.asarray(env_ids, np.int64))

    def spot(self, rows: NDArray[np.int64]) -> None:
        """SMACv2's spotting pass for battles ``rows`` (:mod:`cmarl_envs.skirmish.spotting`); sets ``cut``."""
        bt = self.battle
        sim.own_arrays(bt)
        _kernel.spot_enemies(
            bt.team, bt.utype, bt.pos, bt.hp, self.n_allies, rows, self.spotter, self.seeds, self.t, sim.TABLE, self.cut
        )

    # --------------------------------------------------------------------- step
    def step(self, actions: NDArray[Any]) -> None:
        """The allies' actions and the scripted enemy's orders, 8 ticks, the reward: one compiled call."""
        bt, B = self.battle, self.num_envs
        sim.own_arrays(bt)
        a = np.array(actions, np.int64, order="C")  # a copy: it becomes last_actions
        reward, won, over = np.empty(B), np.empty(B, bool), np.empty(B, bool)
        _kernel.env_step(
            bt.team,
            bt.utype,
            bt.pos,
            bt.hp,
            bt.shield,
            bt.cooldown,
            bt.energy,
            bt.since_damage,
            a,
            self.n_allies,
            self.goal,
            self._difficulty,
            self.held,
            sim.TICKS_PER_STEP,
            self.max_reward,
            self._bonuses,
            sim.TABLE,
            self._constants,
            *self._orders,
            reward,
            won,
            over,
        )
        self._reward, self._won, self._over = reward, won, over
        self.last_actions = a
        self.t += 1
        if self.quirk:
            self.spot(self._all_rows)

    # ----------------------------------------------------------------- getters
    def _view(self) -> tuple[Any, NDArray[np.float32], NDArray[np.float32], NDArray[np.int8]]:
        """``(key, obs, state, mask)`` of the current battle state, computed in one compiled call."""
        bt = self.battle
        key = (
            bt.hp.tobytes(),
            bt.pos.tobytes(),
            bt.shield.tobytes(),
            bt.cooldown.tobytes(),
            bt.energy.tobytes(),
            bt.utype.tobytes(),
            self.last_actions.tobytes(),
            self.agent_to_entity.tobytes(),
            self.cut.tobytes(),
        )
        v = self._views
        if v is not None and v[0] == key:
            return v
        sim.own_arrays(bt)
        B, n = self.num_envs, self.n_allies
        obs = np.empty((B, n, self.obs_dim), np.float32)
        state = np.empty((B, self.state_dim), np.float32)
        mask = np.empty((B, n, self.n_actions), np.int8)
        _kernel.observe(
            bt.team,
            bt.utype,
            bt.pos,
            bt.hp,
            bt.shield,
            bt.cooldown,
            bt.energy,
            np.ascontiguousarray(self.last_actions, np.int64),
            np.ascontiguousarray(self.agent_to_entity, np.int64),
            n,
            int(self.shields),
            self.cut,
            sim.TABLE,
            self._constants,
            obs,
            state,
            mask,
        )
        self._views = v = (key, obs, state, mask)
        return v

    def observations(self) -> NDArray[np.float32]:
        return self._view()[1].copy()

    def state(self, observations: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
        return self._view()[2].copy()

    def action_mask(self) -> NDArray[np.int8]:
        return self._view()[3].copy()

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
        """Battle ``b`` with the last step's attacks, heals and splashes (:mod:`cmarl_envs.skirmish.draw`)."""
        from cmarl_envs.skirmish.draw import BattleDrawer

        if self._drawer is None:  # made at the first frame: nothing of it exists without rendering
            self._drawer = BattleDrawer(self.n_allies, self.scenario.name)
        kind, _, target = self._orders
        return self._drawer.draw(
            self.battle, b, labels, step=int(self.t[b]), kind=kind[b], target=target[b], step_seconds=self.step_seconds
        )


class SkirmishEnv(CMARLParallelEnv):
    __doc__ = __doc__
    task_class = SkirmishTask
    metadata = {"render_modes": ["rgb_array"], "name": "skirmish_v0", "render_fps": 4}

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.metadata = {**self.metadata, "name": f"{self.task.scenario.name}_v0"}
