"""Wheel: agents spin a line pinned at its centre at a target angular speed.

## Description
VMAS's ``wheel`` (``vmas/scenarios/wheel.py``) on pymunk. A line of length
``line_length`` and mass ``line_mass`` (moment ``m L^2 / 12``) is pinned at the origin by a
pivot joint: it only rotates. ``n_agents`` discs push it; the team is paid for keeping the
line's angular speed, in either direction, at ``desired_velocity``. Drag also slows the
line, so holding the speed takes a steady push.

## Action Space
``Discrete(9)`` (stay and eight directions, VMAS >= 1.3.4), ``Discrete(5)`` with
``n_discrete_actions=5``, or ``Box(-1, 1, (2,))`` with ``continuous_actions=True``; the
force is the unit action times 0.6 N (VMAS's ``u_multiplier``) times ``agent_force_scale``.

## Observation Space
``Box(-inf, inf, (13,), float32)``, with ``e = (L / 2) (cos theta, sin theta)``:

| index | observation |
|---|---|
| 0-1 | own position |
| 2-3 | own velocity |
| 4-5 | line centre - own position |
| 6-7 | line end ``centre + e`` - own position |
| 8-9 | line end ``centre - e`` - own position |
| 10 | line angle ``theta`` mod pi |
| 11 | line angular speed ``abs(omega)`` |
| 12 | ``abs(abs(omega) - desired_velocity)`` |

Shown context features (``obs_context_features``) are appended.

## Rewards
Team reward ``-abs(abs(omega) - desired_velocity)``: never positive, 0 at the target speed.

## Starting State
The line at the origin, at angle ``line_angle``, at rest; agent ``j`` at rest at
``(agent_x[j], agent_y[j])``. Agents may start overlapping the line or each other: the
contact solver pushes them apart over the first steps, as VMAS's springs do.

## Episode End
Never terminated; truncated after ``max_cycles`` (default 100) steps.

## Context
| feature | default | train | test | unit |
|---|---|---|---|---|
| line_length | 1 | [0.8, 1.2] | [0.5, 0.8) and (1.2, 2] | m |
| line_mass | 30 | [20, 40] | [10, 20) and (40, 60] | kg |
| desired_velocity | 0.05 | [0.03, 0.07] | [0.01, 0.03) and (0.07, 0.12] | rad/s |
| line_angle | 0 | [-pi/4, pi/4] | [-pi/2, -pi/4) and (pi/4, pi/2] | rad |
| agent_x (per agent) | 0.25 | [-1, 1] | [-1.3, -1) and (1, 1.3] | m |
| agent_y (per agent) | -0.1 | [-1, 1] | [-1.3, -1) and (1, 1.3] | m |
| drag | 0.25 | [0.2, 0.3] | [0.1, 0.2) and (0.3, 0.4] | 1/step |
| agent_force_scale (per agent) | 1 | [0.7, 1.3] | [0.4, 0.7) and (1.3, 1.6] | x |

``line_length`` defaults to BenchMARL's 1 (VMAS's own default, 2, lies in the test band).
A line at ``theta`` and at ``theta + pi`` is the same line, so the angle bands split lines
by orientation: near-horizontal ones for training, near-vertical ones for testing. VMAS
draws the angle from ``[-pi/2, pi/2]`` and agents from ``[-1, 1]^2``, with no fixed start;
the default puts every agent at ``(0.25, -0.1)``, just below the line (pymunk separates them).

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
from cmarl_envs.physics._shapes import circle, segment_shape
from cmarl_envs.physics._task import PhysicsTask, drag_feature, force_scale_feature

AGENT_RADIUS = 0.03
LINE_LENGTH = 1.0  # m, BenchMARL's (VMAS: 2)
LINE_MASS = 30.0  # kg
DESIRED_VELOCITY = 0.05  # rad/s
# VMAS has no fixed start. A scalar default puts every agent at one spot (pymunk separates
# them): just below the right half of the line, so that the default context can be spun.
AGENT_X, AGENT_Y = 0.25, -0.1


def context_features(n_agents: int) -> tuple[ContextFeature, ...]:
    """Wheel's context features for ``n_agents`` agents."""
    spawn = (-1.3, 1.3, (-1.0, 1.0))
    quarter = np.pi / 4
    return (
        ContextFeature("line_length", LINE_LENGTH, 0.5, 2.0, (0.8, 1.2), unit="m", description="length of the line"),
        ContextFeature("line_mass", LINE_MASS, 10.0, 60.0, (20.0, 40.0), unit="kg", description="mass of the line"),
        ContextFeature(
            "desired_velocity",
            DESIRED_VELOCITY,
            0.01,
            0.12,
            (0.03, 0.07),
            unit="rad/s",
            description="target angular speed of the line",
        ),
        ContextFeature(
            "line_angle",
            0.0,
            -2 * quarter,
            2 * quarter,
            (-quarter, quarter),
            unit="rad",
            description="start angle of the line",
        ),
        ContextFeature(
            "agent_x", AGENT_X, *spawn, unit="m", description="agent start position, x", size=n_agents, per_agent=True
        ),
        ContextFeature(
            "agent_y", AGENT_Y, *spawn, unit="m", description="agent start position, y", size=n_agents, per_agent=True
        ),
        drag_feature(),
        force_scale_feature(n_agents),
    )


class WheelTask(PhysicsTask):
    """B wheel episodes on pymunk."""

    name = "wheel"
    default_max_cycles = 100
    force_multiplier = 0.6
    world_bytes = 150_000

    def __init__(
        self, num_envs: int, n_agents: int = 4, continuous_actions: bool = False, n_discrete_actions: int = 9
    ) -> None:
        n_agents = check_int("n_agents", n_agents)
        if n_agents < 1:
            raise ValueError(f"wheel needs n_agents >= 1, got {n_agents}")
        self.n_agents = n_agents
        super().__init__(num_envs, continuous_actions, n_discrete_actions)
        self.obs_dim, self.state_dim = 13, 13 * n_agents
        self.features = context_features(n_agents)
        self.world = self.physics_engine(num_envs, self._build_world)
        self.LINE = n_agents
        self.line_length = np.full(num_envs, LINE_LENGTH)
        self.desired_velocity = np.full(num_envs, DESIRED_VELOCITY)
        self._error = np.zeros(num_envs)  # abs(abs(omega) - desired_velocity) after the last step
        self._error_sum = np.zeros(num_envs)
        self._steps = np.zeros(num_envs, np.int64)

    def _build_world(self, space: pymunk.Space, static: pymunk.Body) -> list[pymunk.Body]:
        agents = [circle(space, 1.0, AGENT_RADIUS) for _ in range(self.n_agents)]
        line = pymunk.Body(LINE_MASS, LINE_MASS * LINE_LENGTH**2 / 12)
        space.add(line, segment_shape(line, (-LINE_LENGTH / 2, 0.0), (LINE_LENGTH / 2, 0.0)))
        space.add(pymunk.PivotJoint(static, line, (0.0, 0.0), (0.0, 0.0)))
        return [*agents, line]

    def reset_envs(self, env_ids: NDArray[np.int64], contexts: list[dict[str, Any]]) -> None:
        w = self.world
        for b, ctx in zip(env_ids, contexts):
            L, m = ctx["line_length"], ctx["line_mass"]
            line = w.reset_env(b)[self.LINE]
            line.mass, line.moment = m, m * L**2 / 12
            next(iter(line.shapes)).unsafe_set_endpoints((-L / 2, 0.0), (L / 2, 0.0))
            w.place(b, self.LINE, (0.0, 0.0), ctx["line_angle"])
            for i, xy in enumerate(zip(ctx["agent_x"], ctx["agent_y"])):
                w.place(b, i, xy)
            self.line_length[b] = L
            self.desired_velocity[b] = ctx["desired_velocity"]
            w.drag[b] = ctx["drag"]
            self.force_scale[b] = ctx["agent_force_scale"]
        w.sync(env_ids)
        self._error[env_ids] = self.desired_velocity[env_ids]
        self._error_sum[env_ids] = 0.0
        self._steps[env_ids] = 0

    def step(self, actions: NDArray[Any]) -> None:
        w = self.world
        self.apply_agent_forces(actions)
        w.step()
        self._error = np.abs(np.abs(w.angvel[:, self.LINE]) - self.desired_velocity)
        self._error_sum += self._error
        self._steps += 1

    def observations(self) -> NDArray[np.float32]:
        w, n = self.world, self.n_agents
        pos = w.pos[:, :n]  # [B, n, 2]
        theta, omega = w.angle[:, self.LINE], w.angvel[:, self.LINE]  # [B]
        half = np.empty((self.num_envs, 1, 2))  # [B, 1, 2]: centre-to-end vector e
        half[:, 0, 0] = np.cos(theta)
        half[:, 0, 1] = np.sin(theta)
        half *= (self.line_length / 2)[:, None, None]
        obs = np.empty((self.num_envs, n, 13), np.float32)
        obs[..., 0:2] = pos
        obs[..., 2:4] = w.vel[:, :n]
        to_centre = w.pos[:, self.LINE][:, None] - pos  # [B, n, 2]
        obs[..., 4:6] = to_centre
        obs[..., 6:8] = to_centre + half
        obs[..., 8:10] = to_centre - half
        obs[..., 10] = np.mod(theta, np.pi)[:, None]
        obs[..., 11] = np.abs(omega)[:, None]
        obs[..., 12] = self._error[:, None]
        return obs

    def team_reward(self) -> NDArray[np.float64]:
        return -self._error

    def terminated(self) -> NDArray[np.bool_]:
        return np.zeros(self.num_envs, bool)

    def episode_stats(self, b: int) -> dict[str, Any]:
        mean = self._error_sum[b] / max(int(self._steps[b]), 1)
        return {"mean_speed_error": float(mean), "final_angular_speed": float(abs(self.world.angvel[b, self.LINE]))}

    def render(self, b: int, labels: list[str]) -> NDArray[np.uint8]:
        from cmarl_envs.physics._draw import draw_world

        speed = abs(float(self.world.angvel[b, self.LINE]))
        note = f"target |omega| {float(self.desired_velocity[b]):.2f} rad/s, now {speed:.2f}"
        return draw_world(self.world, b, self.n_agents, labels, extent=1.4, notes=[note])


class WheelEnv(CMARLParallelEnv):
    __doc__ = __doc__
    task_class = WheelTask
    metadata = {"render_modes": ["rgb_array"], "name": "wheel_v0", "render_fps": 10}
