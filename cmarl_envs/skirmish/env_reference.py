"""The skirmish env's per-step work in plain numpy, kept as the reference for the compiled one.

:class:`NumpySkirmishTask` is :class:`~cmarl_envs.skirmish.env.SkirmishTask` with the numpy
step (the scripted AI of :mod:`cmarl_envs.skirmish.ai`, the kernel of
:mod:`cmarl_envs.skirmish.sim_reference`, the reward) and the numpy observations, state and
action mask the family shipped with. ``tests/cmarl_envs/skirmish/test_kernel.py`` checks that
the compiled task agrees with it bit for bit. It is slow; use it for checks only.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.skirmish import ai, sim, sim_reference, spotting
from cmarl_envs.skirmish.env import KILL_BONUS, N_MOVES, RETURN_SCALE, WIN_BONUS, SkirmishTask
from cmarl_envs.skirmish.scenarios import MAP_SIZE
from cmarl_envs.skirmish.sim import COOLDOWN, HEALS, SHIELD, SIGHT, Battle, max_hp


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

    def __init__(self, ut: NDArray[np.int64], team: NDArray[np.int64], n: int, eye3: NDArray[np.float64]) -> None:
        self.key = ut.tobytes()
        self.max_hp = max_hp(ut, team)
        self.max_shield = np.maximum(SHIELD[ut], 1.0)
        self.bits = eye3[ut % 3]
        self.sight = SIGHT[ut[:, :n]][:, :, None]
        self.heals = HEALS[ut[:, :n]]
        self.any_heals = bool(self.heals.any())
        self.cooldown_div = np.maximum(COOLDOWN[ut[:, :n]], 1e-9)


class NumpySkirmishTask(SkirmishTask):
    """:class:`~cmarl_envs.skirmish.env.SkirmishTask` stepped and observed with numpy only."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        n = self.n_allies
        # other_allies[i, k]: the k-th other ally of ally i, in entity order.
        k = np.arange(n - 1)[None, :]
        self._others = k + (k >= np.arange(n)[:, None])
        self._geo: _Geometry | None = None
        self._mask: tuple[Any, NDArray[np.int8]] | None = None
        self._eye3 = np.eye(3)
        self._rows_n = np.arange(n)[:, None]
        self._static_cache: _Static | None = None
        self._eye_actions = np.eye(self.n_actions)

    def orders(self, actions: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
        """``(kind, direction, target)`` of every unit: the allies' actions, the enemy AI's."""
        n, bt = self.n_allies, self.battle
        g = self._geometry()
        if self.difficulty == "smacv2":
            kind, direction, target = ai.smacv2_orders(bt, 1, self.held, g.dist)
        else:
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
        sim_reference.step(bt, *self.orders(actions), dt=self.dt)
        after = (bt.hp + bt.shield)[:, n:].sum(1)
        kills = (before_alive & ~bt.alive[:, n:]).sum(1)
        allies_out, enemies_out = self._wiped_out()
        won = enemies_out & ~allies_out
        raw = np.maximum(0.0, before - after + KILL_BONUS * kills) + WIN_BONUS * won
        self._reward = raw / (self.max_reward / RETURN_SCALE)
        self._won, self._over = won, allies_out | enemies_out
        self.last_actions = actions.astype(np.int64)
        self.t += 1
        if self.quirk:
            self.spot(np.arange(self.num_envs))

    def spot(self, rows: NDArray[np.int64]) -> None:
        self.cut[rows] = spotting.spot_enemies(self.battle, self.n_allies, rows, self.spotter, self.seeds, self.t)

    def _wiped_out(self) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """Whether each side has no unit left but medivacs."""
        n, bt = self.n_allies, self.battle
        fighting = bt.alive & ~HEALS[bt.utype]
        return ~fighting[:, :n].any(1), ~fighting[:, n:].any(1)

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
        cols = [(bt.hp / max_hp(bt.utype, bt.team))[..., None]]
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
            st = self._static_cache = _Static(ut, self.battle.team, self.n_allies, self._eye3)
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
        vis_e &= np.arange(m)[None, None, :] >= self.cut[:, :, None]  # SMACv2's quirk (cut 0: off)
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
