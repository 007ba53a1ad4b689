"""Reverse transport: agents inside a hollow box push it, from within, onto a goal.

## Description
VMAS's ``reverse_transport`` (``vmas/scenarios/reverse_transport.py``) on pymunk.
``n_agents`` discs start inside a hollow 0.6 x 0.6 box (the package, four walls on one
body of mass ``package_mass``, which translates but never rotates). They can only move it
by pushing its walls from the inside. The team is paid for bringing the package closer
to a goal disc of radius 0.09 that does not collide with anything.

## Action Space
``Discrete(9)`` (stay and eight directions, VMAS >= 1.3.4), ``Discrete(5)`` with
``n_discrete_actions=5``, or ``Box(-1, 1, (2,))`` with ``continuous_actions=True``; the
force is the unit action times 0.5 N (VMAS's ``u_multiplier``) times ``agent_force_scale``.

## Observation Space
``Box(-inf, inf, (10,), float32)``:

| index | observation |
|---|---|
| 0-1 | own position |
| 2-3 | own velocity |
| 4-5 | package velocity |
| 6-7 | package position - own position |
| 8-9 | package position - goal position |

Shown context features (``obs_context_features``) are appended.

## Rewards
Team reward ``100 * (d_{t-1} - d_t)``, with ``d`` the package-goal centre distance, paid
only on steps that end with the package off the goal: the step that reaches it pays 0.

## Starting State
The package at ``(package_x, package_y)``, agent ``j`` at the package centre plus
``(agent_offset_x[j], agent_offset_y[j])`` (agents may overlap each other and are pushed
apart), the goal at ``(goal_x, goal_y)``; everything at rest.

## Episode End
Terminated when the package is on the goal: the goal disc overlaps the box (its centre is
inside the box, or closer to the walls than ``0.09 + 4/600``, VMAS's box-sphere
``is_overlapping``); truncated after ``max_cycles`` (default 100) steps. As in VMAS,
about one train context in eight starts with the goal already on the package: that
episode ends after one step, with reward 0.

## Context
| feature | default | train | test | unit |
|---|---|---|---|---|
| package_x | 0 | [-1, 1] | [-1.3, -1) and (1, 1.3] | m |
| package_y | 0 | [-1, 1] | [-1.3, -1) and (1, 1.3] | m |
| goal_x | 0.4 | [-1, 1] | [-1.3, -1) and (1, 1.3] | m |
| goal_y | 0.4 | [-1, 1] | [-1.3, -1) and (1, 1.3] | m |
| agent_offset_x (per agent) | 0.2 | [-0.2, 0.2] | [-0.27, -0.2) and (0.2, 0.27] | m |
| agent_offset_y (per agent) | 0.2 | [-0.2, 0.2] | [-0.27, -0.2) and (0.2, 0.27] | m |
| package_mass | 50 | [35, 70] | [20, 35) and (70, 100] | kg |
| drag | 0.25 | [0.2, 0.3] | [0.1, 0.2) and (0.3, 0.4] | 1/step |
| agent_force_scale (per agent) | 1 | [0.7, 1.3] | [0.4, 0.7) and (1.3, 1.6] | x |

VMAS draws package, goal and offsets uniformly from ``[-1, 1]`` and ``[-0.27, 0.27]``;
offsets cannot leave the box, so their test band is the strip along the walls. VMAS has
no fixed start: the defaults put the goal off the package and every agent in the box
corner toward it, so that the default context is a real, solvable episode.

## Arguments
``n_agents=4`` (VMAS's and BenchMARL's), the discrete/continuous switches above, and every
argument of :class:`~cmarl_envs.core.base.CMARLParallelEnv`.

## Version History
* v0: initial release.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pymunk
from numpy.typing import NDArray

from cmarl_envs.core.base import CMARLParallelEnv
from cmarl_envs.core.checks import check_int
from cmarl_envs.core.context import ContextFeature
from cmarl_envs.physics._shapes import LINE_MIN_DIST, circle, segment_shape
from cmarl_envs.physics._task import PhysicsTask, drag_feature, force_scale_feature

AGENT_RADIUS = 0.03
GOAL_RADIUS = 0.09
PACKAGE_LENGTH = 0.6  # along x, m
PACKAGE_WIDTH = 0.6  # along y, m
PACKAGE_MASS = 50.0  # kg
SPAWN_HALF = PACKAGE_LENGTH / 2 - AGENT_RADIUS  # 0.27: VMAS's offset range
# VMAS has no fixed start. The default context is a short, solvable push: the goal off
# the package, every agent (a scalar default puts them at one spot, and pymunk separates
# them) in the box corner toward it.
GOAL_DEFAULT = 0.4
OFFSET_DEFAULT = 0.2
SHAPING_FACTOR = 100.0
SUBSTEPS = 5  # VMAS's world substeps for this scenario


def context_features(n_agents: int) -> tuple[ContextFeature, ...]:
    """Reverse transport's context features for ``n_agents`` agents."""
    where = (-1.3, 1.3, (-1.0, 1.0))
    offset = (OFFSET_DEFAULT, -SPAWN_HALF, SPAWN_HALF, (-0.2, 0.2))
    return (
        ContextFeature("package_x", 0.0, *where, unit="m", description="start position of the package, x"),
        ContextFeature("package_y", 0.0, *where, unit="m", description="start position of the package, y"),
        ContextFeature("goal_x", GOAL_DEFAULT, *where, unit="m", description="goal position, x"),
        ContextFeature("goal_y", GOAL_DEFAULT, *where, unit="m", description="goal position, y"),
        ContextFeature(
            "agent_offset_x",
            *offset,
            unit="m",
            description="agent start relative to the package centre, x",
            size=n_agents,
            per_agent=True,
        ),
        ContextFeature(
            "agent_offset_y",
            *offset,
            unit="m",
            description="agent start relative to the package centre, y",
            size=n_agents,
            per_agent=True,
        ),
        ContextFeature("package_mass", PACKAGE_MASS, 20.0, 100.0, (35.0, 70.0), unit="kg", description="package mass"),
        drag_feature(),
        force_scale_feature(n_agents),
    )


class ReverseTransportTask(PhysicsTask):
    """B reverse-transport episodes on pymunk."""

    name = "reverse_transport"
    default_max_cycles = 100
    force_multiplier = 0.5
    world_bytes = 240_000

    def __init__(
        self, num_envs: int, n_agents: int = 4, continuous_actions: bool = False, n_discrete_actions: int = 9
    ) -> None:
        n_agents = check_int("n_agents", n_agents)
        if n_agents < 1:
            raise ValueError(f"reverse_transport needs n_agents >= 1, got {n_agents}")
        self.n_agents = n_agents
        super().__init__(num_envs, continuous_actions, n_discrete_actions)
        self.obs_dim, self.state_dim = 10, 10 * n_agents
        self.features = context_features(n_agents)
        self.world = self.physics_engine(num_envs, self._build_world, substeps=SUBSTEPS)
        self.PKG = n_agents
        self.goal = np.zeros((num_envs, 2))
        self.prev_dist = np.zeros(num_envs)
        self._on_goal = np.zeros(num_envs, bool)

    def _build_world(self, space: pymunk.Space, static: pymunk.Body) -> list[pymunk.Body]:
        agents = [circle(space, 1.0, AGENT_RADIUS) for _ in range(self.n_agents)]
        package = pymunk.Body(PACKAGE_MASS, float("inf"))  # translates, never rotates
        hx, hy = PACKAGE_LENGTH / 2, PACKAGE_WIDTH / 2
        corners = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
        walls = [segment_shape(package, corners[k], corners[(k + 1) % 4]) for k in range(4)]
        space.add(package, *walls)
        return [*agents, package]

    def reset_envs(self, env_ids: NDArray[np.int64], contexts: list[dict[str, Any]]) -> None:
        w = self.world
        for b, ctx in zip(env_ids, contexts):
            w.reset_env(b)[self.PKG].mass = ctx["package_mass"]
            px, py = ctx["package_x"], ctx["package_y"]
            w.place(b, self.PKG, (px, py))
            for i, (dx, dy) in enumerate(zip(ctx["agent_offset_x"], ctx["agent_offset_y"])):
                w.place(b, i, (px + dx, py + dy))
            self.goal[b] = (ctx["goal_x"], ctx["goal_y"])
            w.drag[b] = ctx["drag"]
            self.force_scale[b] = ctx["agent_force_scale"]
        w.sync(env_ids)
        self.prev_dist[env_ids] = self._goal_distance()[env_ids]
        self._reward[env_ids] = 0.0
        self._on_goal[env_ids] = False

    def step(self, actions: NDArray[Any]) -> None:
        w = self.world
        self.apply_agent_forces(actions)
        w.step()
        dist = self._goal_distance()
        self._on_goal = self._goal_overlaps_package()
        self._reward = np.where(self._on_goal, 0.0, SHAPING_FACTOR * (self.prev_dist - dist))
        self.prev_dist = dist

    def _goal_distance(self) -> NDArray[np.float64]:
        return np.linalg.norm(self.world.pos[:, self.PKG] - self.goal, axis=-1)

    def _goal_overlaps_package(self) -> NDArray[np.bool_]:
        """VMAS's box-sphere ``is_overlapping``: goal centre inside the box, or near its walls."""
        offset = np.abs(self.goal - self.world.pos[:, self.PKG])  # [B, 2]
        half = np.array([PACKAGE_LENGTH / 2, PACKAGE_WIDTH / 2])
        inside = (offset < half).all(axis=1)
        outside_gap = np.linalg.norm(np.maximum(offset - half, 0.0), axis=1)
        return inside | (outside_gap < GOAL_RADIUS + LINE_MIN_DIST)

    def observations(self) -> NDArray[np.float32]:
        w, n = self.world, self.n_agents
        pos = w.pos[:, :n]  # [B, n, 2]
        pkg = w.pos[:, self.PKG][:, None]  # [B, 1, 2]
        obs = np.empty((self.num_envs, n, 10), np.float32)
        obs[..., 0:2] = pos
        obs[..., 2:4] = w.vel[:, :n]
        obs[..., 4:6] = w.vel[:, self.PKG][:, None]
        obs[..., 6:8] = pkg - pos
        obs[..., 8:10] = pkg - self.goal[:, None]
        return obs

    def terminated(self) -> NDArray[np.bool_]:
        return self._on_goal

    def episode_stats(self, b: int) -> dict[str, Any]:
        return {"success": bool(self._on_goal[b]), "final_distance": float(self.prev_dist[b])}

    def render(self, b: int, labels: list[str]) -> NDArray[np.uint8]:
        from cmarl_envs.physics._draw import draw_world

        return draw_world(self.world, b, self.n_agents, labels, extent=1.7, goals=[(self.goal[b], GOAL_RADIUS)])


class ReverseTransportEnv(CMARLParallelEnv):
    __doc__ = __doc__
    task_class = ReverseTransportTask
    metadata = {"render_modes": ["rgb_array"], "name": "reverse_transport_v0", "render_fps": 10}
