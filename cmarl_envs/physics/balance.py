"""Balance: agents carry a line with a package on it up to a goal, without dropping it.

## Description
VMAS's ``balance`` (``vmas/scenarios/balance.py``) on pymunk. ``n_agents`` discs start
under a line of length ``line_length`` lying above the floor; a package rests on the line.
Gravity pulls on everything. The team is paid for bringing the package closer to the goal
in the upper half of the world, and loses when the line or package touches the floor.

## Action Space
``Discrete(9)`` (stay and eight directions, VMAS >= 1.3.4), ``Discrete(5)`` with
``n_discrete_actions=5``, or ``Box(-1, 1, (2,))`` with ``continuous_actions=True``; the
force is the unit action times 0.7 N (VMAS's ``u_multiplier``) times ``agent_force_scale``.

## Observation Space
``Box(-inf, inf, (16,), float32)``:

| index | observation |
|---|---|
| 0-1 | own position |
| 2-3 | own velocity |
| 4-5 | own position - package position |
| 6-7 | own position - line position |
| 8-9 | package position - goal position |
| 10-11 | package velocity |
| 12-13 | line velocity |
| 14 | line angular velocity |
| 15 | line angle mod pi |

Shown context features (``obs_context_features``) are appended.

## Rewards
Team reward ``100 * (d_{t-1} - d_t) + ground``, with ``d`` the package-goal distance and
``ground = -10`` on a step where the line or the package touches the floor.

## Starting State
The line lies at ``(line_x, -0.94)``, the package on it at ``package_offset`` of its usable
half-length, the agents evenly spread under the line at ``y = -1``.

## Episode End
Terminated when the package or line touches the floor, or the package reaches the goal
(centre distance below 0.1); truncated after ``max_cycles`` (default 100) steps.

## Context
| feature | default | train | test | unit |
|---|---|---|---|---|
| package_mass | 5 | [3, 7] | [1, 3) and (7, 12] | kg |
| line_length | 0.8 | [0.7, 0.9] | [0.5, 0.7) and (0.9, 1.1] | m |
| goal_x | 0 | [-1, 1] | [-1.3, -1) and (1, 1.3] | m |
| goal_y | 0.5 | [0, 1] | [-0.4, 0) | m |
| line_x | 0 | [-0.6, 0.6] | [-0.8, -0.6) and (0.6, 0.8] | m |
| package_offset | 0 | [-0.8, 0.8] | [-1, -0.8) and (0.8, 1] | fraction of the half-line |
| drag | 0.25 | [0.2, 0.3] | [0.1, 0.2) and (0.3, 0.4] | 1/step |
| agent_force_scale (per agent) | 1 | [0.7, 1.3] | [0.4, 0.7) and (1.3, 1.6] | x |

## Arguments
``n_agents=4`` (BenchMARL's; VMAS's default is 3), the discrete/continuous switches above,
and every argument of :class:`~cmarl_envs.core.base.CMARLParallelEnv`.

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
from cmarl_envs.physics._shapes import LINE_MIN_DIST, box_shape, circle, segment_shape
from cmarl_envs.physics._task import PhysicsTask, drag_feature, force_scale_feature

AGENT_RADIUS = 0.03
PACKAGE_RADIUS = 0.05
GOAL_RADIUS = 0.05
LINE_MASS = 5.0
LINE_Y = -1.0 + 2 * AGENT_RADIUS  # -0.94
AGENT_Y = -1.0
FLOOR_TOP = -1.0 - AGENT_RADIUS  # -1.03: the floor is a 10 x 1 box centred at y = -1.53
SHAPING_FACTOR = 100.0
FALL_REWARD = -10.0
GRAVITY = (0.0, -0.05)


def context_features(n_agents: int) -> tuple[ContextFeature, ...]:
    """Balance's context features for ``n_agents`` agents."""
    return (
        ContextFeature("package_mass", 5.0, 1.0, 12.0, (3.0, 7.0), unit="kg", description="mass of the package"),
        ContextFeature("line_length", 0.8, 0.5, 1.1, (0.7, 0.9), unit="m", description="length of the carried line"),
        ContextFeature("goal_x", 0.0, -1.3, 1.3, (-1.0, 1.0), unit="m", description="goal position, x"),
        ContextFeature("goal_y", 0.5, -0.4, 1.0, (0.0, 1.0), unit="m", description="goal position, y"),
        ContextFeature("line_x", 0.0, -0.8, 0.8, (-0.6, 0.6), unit="m", description="start position of the line, x"),
        ContextFeature(
            "package_offset",
            0.0,
            -1.0,
            1.0,
            (-0.8, 0.8),
            unit="fraction",
            description="start of the package along the line, as a fraction of L/2 - 0.05",
        ),
        drag_feature(),
        force_scale_feature(n_agents),
    )


class BalanceTask(PhysicsTask):
    """B balance episodes on pymunk."""

    name = "balance"
    default_max_cycles = 100
    force_multiplier = 0.7
    world_bytes = 270_000

    def __init__(
        self, num_envs: int, n_agents: int = 4, continuous_actions: bool = False, n_discrete_actions: int = 9
    ) -> None:
        n_agents = check_int("n_agents", n_agents)
        if n_agents < 2:
            raise ValueError(f"balance needs n_agents >= 2, got {n_agents}")
        self.n_agents = n_agents
        super().__init__(num_envs, continuous_actions, n_discrete_actions)
        self.obs_dim, self.state_dim = 16, 16 * n_agents
        self.features = context_features(n_agents)
        self.world = self.physics_engine(num_envs, self._build_world, gravity=GRAVITY, y_semidim=1.0)
        self.PKG, self.LINE = n_agents, n_agents + 1
        self.goal = np.zeros((num_envs, 2))
        self.line_length = np.full(num_envs, 0.8)
        self.prev_dist = np.zeros(num_envs)
        self._ground = np.zeros(num_envs, bool)
        self._on_goal = np.zeros(num_envs, bool)

    def _build_world(self, space: pymunk.Space, static: pymunk.Body) -> list[pymunk.Body]:
        agents = [circle(space, 1.0, AGENT_RADIUS) for _ in range(self.n_agents)]
        package = circle(space, 5.0, PACKAGE_RADIUS)
        line = pymunk.Body(LINE_MASS, LINE_MASS * 0.8**2 / 12)
        space.add(line, segment_shape(line, (-0.4, 0.0), (0.4, 0.0)))
        space.add(box_shape(static, (0.0, FLOOR_TOP - 0.5), (10.0, 1.0)))
        return [*agents, package, line]

    def reset_envs(self, env_ids: NDArray[np.int64], contexts: list[dict[str, Any]]) -> None:
        n, w = self.n_agents, self.world
        for b, ctx in zip(env_ids, contexts):
            L = ctx["line_length"]
            bodies = w.reset_env(b)
            bodies[self.PKG].mass = ctx["package_mass"]
            line = bodies[self.LINE]
            line.moment = LINE_MASS * L**2 / 12
            next(iter(line.shapes)).unsafe_set_endpoints((-L / 2, 0.0), (L / 2, 0.0))
            x0 = ctx["line_x"]
            w.place(b, self.LINE, (x0, LINE_Y))
            dx = ctx["package_offset"] * (L / 2 - PACKAGE_RADIUS)
            w.place(b, self.PKG, (x0 + dx, LINE_Y + PACKAGE_RADIUS + LINE_MIN_DIST))
            for i in range(n):
                w.place(b, i, (x0 - (L - AGENT_RADIUS) / 2 + i * (L - AGENT_RADIUS) / (n - 1), AGENT_Y))
            self.goal[b] = (ctx["goal_x"], ctx["goal_y"])
            self.line_length[b] = L
            w.drag[b] = ctx["drag"]
            self.force_scale[b] = ctx["agent_force_scale"]
        w.sync(env_ids)
        self.prev_dist[env_ids] = self._goal_distance()[env_ids]
        self._reward[env_ids] = 0.0
        self._ground[env_ids] = False
        self._on_goal[env_ids] = False

    def step(self, actions: NDArray[Any]) -> None:
        w = self.world
        self.apply_agent_forces(actions)
        w.step()
        dist = self._goal_distance()
        self._ground = self._touches_floor()
        self._on_goal = dist < PACKAGE_RADIUS + GOAL_RADIUS
        self._reward = SHAPING_FACTOR * (self.prev_dist - dist) + np.where(self._ground, FALL_REWARD, 0.0)
        self.prev_dist = dist

    def _goal_distance(self) -> NDArray[np.float64]:
        return np.linalg.norm(self.world.pos[:, self.PKG] - self.goal, axis=-1)

    def _touches_floor(self) -> NDArray[np.bool_]:
        w = self.world
        package = w.pos[:, self.PKG, 1] - FLOOR_TOP < PACKAGE_RADIUS + LINE_MIN_DIST
        lowest_end = w.pos[:, self.LINE, 1] - np.abs(np.sin(w.angle[:, self.LINE])) * self.line_length / 2
        line = lowest_end - FLOOR_TOP < 2 * LINE_MIN_DIST
        return package | line

    def observations(self) -> NDArray[np.float32]:
        w, n = self.world, self.n_agents
        pos, vel = w.pos[:, :n], w.vel[:, :n]
        pkg, line = w.pos[:, self.PKG][:, None], w.pos[:, self.LINE][:, None]
        shared = np.concatenate(
            [
                w.pos[:, self.PKG] - self.goal,
                w.vel[:, self.PKG],
                w.vel[:, self.LINE],
                w.angvel[:, self.LINE, None],
                np.mod(w.angle[:, self.LINE], np.pi)[:, None],
            ],
            axis=1,
        )  # [B, 8]
        shared = np.broadcast_to(shared[:, None], (self.num_envs, n, 8))
        return np.concatenate([pos, vel, pos - pkg, pos - line, shared], axis=2).astype(np.float32)

    def terminated(self) -> NDArray[np.bool_]:
        return self._ground | self._on_goal

    def episode_stats(self, b: int) -> dict[str, Any]:
        return {"success": bool(self._on_goal[b]), "fell": bool(self._ground[b])}

    def render(self, b: int, labels: list[str]) -> NDArray[np.uint8]:
        from cmarl_envs.physics._draw import draw_world

        return draw_world(self.world, b, self.n_agents, labels, extent=1.3, goals=[(self.goal[b], GOAL_RADIUS)])


class BalanceEnv(CMARLParallelEnv):
    __doc__ = __doc__
    task_class = BalanceTask
    metadata = {"render_modes": ["rgb_array"], "name": "balance_v0", "render_fps": 10}
