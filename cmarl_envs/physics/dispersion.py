"""Dispersion: agents leave a common start and spread out to eat every piece of food.

## Description
VMAS's ``dispersion`` (``vmas/scenarios/dispersion.py``) on pymunk, with BenchMARL's
settings (``n_agents=4``, ``n_food=4``, ``share_reward=True``, ``food_radius=0.02``,
``penalise_by_time=False``). ``n_agents`` point masses (radius 0.035, mass
``agent_mass``) start together at the origin of the world ``[-1, 1]^2``; ``n_food``
pieces of food lie at the context's positions. A food is eaten the first step an agent
centre comes within ``0.035 + 0.02`` of it. Agents do not collide with each other or with
the food (their bodies have no shapes): the only physics is force, drag and the clamp of
positions to ``[-1, 1]^2``.

## Action Space
``Discrete(9)`` (stay and eight directions, VMAS >= 1.3.4), ``Discrete(5)`` with
``n_discrete_actions=5``, or ``Box(-1, 1, (2,))`` with ``continuous_actions=True``; the
force is the unit action times 1 N (VMAS's ``u_multiplier``) times ``agent_force_scale``.

## Observation Space
``Box(-inf, inf, (4 + 3 * n_food,), float32)``, 16 by default:

| index | observation |
|---|---|
| 0-1 | own position |
| 2-3 | own velocity |
| 4 + 3k, 5 + 3k | food k position - own position |
| 6 + 3k | food k eaten (0 or 1) |

Eaten food stays in the observation with its flag set. Shown context features
(``obs_context_features``) are appended.

## Rewards
Team reward (VMAS's ``share_reward=True``): +1 for every food eaten at this step, so an
episode returns at most ``n_food``. ``infos[agent]["individual_reward"]`` is VMAS's
``share_reward=False`` term: ``1 / m`` for each not-yet-eaten food the agent is on, with
``m`` the number of agents on that food at this step; the individual rewards sum to the
team reward.

## Starting State
All agents at rest at ``(0, 0)``; food ``k`` at ``(food_x[k], food_y[k])``, none eaten.
Food at the origin (within 0.055) is eaten at the first step.

## Episode End
Terminated when every food is eaten; truncated after ``max_cycles`` (default 100, BenchMARL's)
steps.

## Context
| feature | default | train | test | unit |
|---|---|---|---|---|
| food_x (per food) | 0.5 | [-0.8, 0.8] | [-1, -0.8) and (0.8, 1] | m |
| food_y (per food) | 0.5 | [-0.8, 0.8] | [-1, -0.8) and (0.8, 1] | m |
| agent_mass | 1 | [0.7, 1.4] | [0.4, 0.7) and (1.4, 2.5] | kg |
| drag | 0.25 | [0.2, 0.3] | [0.1, 0.2) and (0.3, 0.4] | 1/step |
| agent_force_scale (per agent) | 1 | [0.7, 1.3] | [0.4, 0.7) and (1.3, 1.6] | x |

VMAS draws every food uniformly in ``[-1, 1]^2``; here the two coordinates are separate
per-food features, so train food lies in ``[-0.8, 0.8]^2`` and test food in the four
0.2 x 0.2 corner squares (each coordinate in its outer band). A per-food feature has one
scalar default, so the default context puts every food at ``(0.5, 0.5)``. With no
collisions, ``agent_mass`` (one mass for the team) and ``agent_force_scale`` (per agent)
act on the dynamics only through acceleration ``F * scale / mass``.

## Arguments
``n_agents=4``, ``n_food=None`` (``n_agents``), ``food_radius=0.02`` (BenchMARL's; VMAS's
default is 0.05), the discrete/continuous switches above, and every argument of
:class:`~cmarl_envs.core.base.CMARLParallelEnv`.

## Version History
* v0: initial release.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pymunk
from numpy.typing import NDArray

from cmarl_envs.core.base import CMARLParallelEnv
from cmarl_envs.core.checks import check_int, check_optional_int, check_real
from cmarl_envs.core.context import ContextFeature
from cmarl_envs.core.memory import array_bytes_per_env
from cmarl_envs.physics._shapes import circle
from cmarl_envs.physics._task import PhysicsTask, drag_feature, force_scale_feature

AGENT_RADIUS = 0.035
POS_RANGE = 1.0  # VMAS's pos_range: the world is [-1, 1]^2, positions clamped


def context_features(n_agents: int, n_food: int) -> tuple[ContextFeature, ...]:
    """Dispersion's context features for ``n_agents`` agents and ``n_food`` food."""
    return (
        ContextFeature(
            "food_x", 0.5, -1.0, 1.0, (-0.8, 0.8), unit="m", description="position of each food, x", size=n_food
        ),
        ContextFeature(
            "food_y", 0.5, -1.0, 1.0, (-0.8, 0.8), unit="m", description="position of each food, y", size=n_food
        ),
        ContextFeature("agent_mass", 1.0, 0.4, 2.5, (0.7, 1.4), unit="kg", description="mass of every agent"),
        drag_feature(),
        force_scale_feature(n_agents),
    )


class DispersionTask(PhysicsTask):
    """B dispersion episodes on pymunk."""

    name = "dispersion"
    default_max_cycles = 100
    force_multiplier = 1.0
    world_bytes = 45_000

    def __init__(
        self,
        num_envs: int,
        n_agents: int = 4,
        n_food: int | None = None,
        food_radius: float = 0.02,
        continuous_actions: bool = False,
        n_discrete_actions: int = 9,
    ) -> None:
        n_agents = check_int("n_agents", n_agents)
        if n_agents < 1:
            raise ValueError(f"dispersion needs n_agents >= 1, got {n_agents}")
        n_food = check_optional_int("n_food", n_food)
        food_radius = check_real("food_radius", food_radius)
        n_food = n_agents if n_food is None else n_food
        if n_food < 1:
            raise ValueError(f"dispersion needs n_food >= 1, got {n_food}")
        if not 0.0 < food_radius <= 0.5:
            raise ValueError(f"food_radius={food_radius}: expected a radius in (0, 0.5] m")
        self.n_agents, self.n_food = n_agents, n_food
        super().__init__(num_envs, continuous_actions, n_discrete_actions)
        self.obs_dim = 4 + 3 * n_food
        self.state_dim = self.obs_dim * n_agents
        self.features = context_features(n_agents, n_food)
        self.eat_distance = AGENT_RADIUS + food_radius
        self.food_radius = food_radius
        self.world = self.physics_engine(num_envs, self._build_world, x_semidim=POS_RANGE, y_semidim=POS_RANGE)
        self.food = np.zeros((num_envs, n_food, 2))
        self.eaten = np.zeros((num_envs, n_food), bool)
        self._individual = np.zeros((num_envs, n_agents))
        self._gaps = (np.empty((num_envs, n_agents, n_food)), np.empty((num_envs, n_agents, n_food)))

    def colliding_bodies(self) -> int:
        return 0  # the agents pass through each other

    def memory_per_env(self) -> float:
        obs_dim = 4 + 3 * self.n_food  # every agent sees every food
        food = array_bytes_per_env(self.n_agents, obs_dim, obs_dim * self.n_agents, 9)
        return super().memory_per_env() + food + 40 * self.n_food

    def size_arguments(self) -> str:
        return f"n_agents={self.n_agents}, n_food={self.n_food}"

    def _build_world(self, space: pymunk.Space, static: pymunk.Body) -> list[pymunk.Body]:
        return [circle(space, 1.0, AGENT_RADIUS, collide=False) for _ in range(self.n_agents)]

    def reset_envs(self, env_ids: NDArray[np.int64], contexts: list[dict[str, Any]]) -> None:
        w, E = self.world, len(env_ids)

        def column(name: str, width: int) -> NDArray[np.float64]:
            return np.array([ctx[name] for ctx in contexts], np.float64).reshape(E, width)

        w.reset_envs(env_ids)
        w.set_masses(env_ids, column("agent_mass", 1))
        w.place_all(env_ids, 0.0)  # every agent at rest at the origin
        self.food[env_ids, :, 0] = column("food_x", self.n_food)
        self.food[env_ids, :, 1] = column("food_y", self.n_food)
        w.drag[env_ids] = column("drag", 1)
        self.force_scale[env_ids] = column("agent_force_scale", self.n_agents)
        w.sync(env_ids)
        self.eaten[env_ids] = False
        self._reward[env_ids] = 0.0
        self._individual[env_ids] = 0.0

    def step(self, actions: NDArray[Any]) -> None:
        w = self.world
        self.apply_agent_forces(actions)
        w.step()
        self._eat()

    def _eat(self) -> None:
        """VMAS's shared and individual eating rewards, then ``eaten |= anyone on it``."""
        pos = self.world.pos
        # dx^2 + dy^2 per axis: the same sum, bit for bit, as einsum over a [B, n, F, 2] gap, a third of its
        # cost, in scratch arrays (at large B fresh temporaries cost more in page faults than the arithmetic)
        dx, dy = self._gaps
        np.subtract(pos[:, : self.n_agents, 0, None], self.food[:, None, :, 0], out=dx)  # [B, n, F]
        np.subtract(pos[:, : self.n_agents, 1, None], self.food[:, None, :, 1], out=dy)
        dx *= dx
        dy *= dy
        dx += dy
        on = dx < self.eat_distance**2  # [B, n, F]
        fresh = on & ~self.eaten[:, None]  # [B, n, F]: on a food nobody has eaten yet
        self._reward = np.zeros(self.num_envs)
        self._individual = np.zeros((self.num_envs, self.n_agents))
        hits = np.flatnonzero(fresh)
        if not hits.size:  # nothing to eat anywhere
            return
        # Only the few envs where something is eaten: the same reductions, on their rows alone.
        envs = np.unique(hits // (self.n_agents * self.n_food))
        fresh = fresh[envs]
        on_count = fresh.sum(axis=1)  # [E, F]
        just_eaten = on_count > 0
        self._reward[envs] = just_eaten.sum(axis=1)
        share = np.divide(1.0, on_count, out=np.zeros(on_count.shape), where=just_eaten)  # [E, F]
        self._individual[envs] = (fresh * share[:, None]).sum(axis=2)
        self.eaten[envs] |= just_eaten

    def observations(self) -> NDArray[np.float32]:
        w, n = self.world, self.n_agents
        pos = w.pos[:, :n]
        obs = np.empty((self.num_envs, n, self.obs_dim), np.float32)  # [B, n, 4 + 3F]
        obs[:, :, 0:2] = pos
        obs[:, :, 2:4] = w.vel[:, :n]
        rel = self._gaps[0]  # scratch [B, n, F]
        obs[:, :, 4::3] = np.subtract(self.food[:, None, :, 0], pos[:, :, 0, None], out=rel)
        obs[:, :, 5::3] = np.subtract(self.food[:, None, :, 1], pos[:, :, 1, None], out=rel)
        obs[:, :, 6::3] = self.eaten[:, None, :]
        return obs

    def individual_reward(self) -> NDArray[np.float64]:
        return self._individual

    def terminated(self) -> NDArray[np.bool_]:
        return self.eaten.all(axis=1)

    def episode_stats(self, b: int) -> dict[str, Any]:
        eaten = int(self.eaten[b].sum())
        return {"success": eaten == self.n_food, "food_eaten": eaten}

    def render(self, b: int, labels: list[str]) -> NDArray[np.uint8]:
        from cmarl_envs.physics._draw import draw_world

        food = [(self.food[b, k], self.food_radius) for k in np.flatnonzero(~self.eaten[b])]
        return draw_world(self.world, b, self.n_agents, labels, extent=1.1, goals=food)


class DispersionEnv(CMARLParallelEnv):
    __doc__ = __doc__
    task_class = DispersionTask
    metadata = {"render_modes": ["rgb_array"], "name": "dispersion_v0", "render_fps": 10}
