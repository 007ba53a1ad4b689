"""Passage: five agents in a plus formation cross a wall through a narrow gap to their goals.

## Description
VMAS's ``passage`` (``vmas/scenarios/passage.py``) on pymunk, with BenchMARL's
``shared_reward=True``. Five discs (radius 0.0333, mass 1) start in a plus formation below
a wall and must reach the same plus formation above it, each agent its own slot. The wall
is a row of 20 static boxes (0.103 x 0.2) centred on ``y = 0``, at
``x_i = -1 - 0.0333 + 0.0515 + 0.103 i``; ``n_passages`` of the boxes are left out, and
each missing box is a gap just wide enough for one agent. The world is ``[-1, 1]^2``
(positions clamped). Agents collide with each other and with the wall.

The gaps are the slots ``(gap_index + k * (20 // n_passages)) mod 20`` for
``k = 0 .. n_passages - 1``: the first gap is the context's ``gap_index`` and any further
ones come every ``20 // n_passages`` slots after it, wrapping around (VMAS draws every gap
slot at random). A gap has no shape at all, so it neither collides nor renders.

VMAS also shuffles which agent takes which formation slot. Here entity ``i`` always takes
slot ``i`` (start and goal); the engine's ``permute_agents`` shuffles which agent name
controls entity ``i``, which is the same randomisation (``env.context["agent_to_entity"]``).

Contacts are pymunk's rigid ones (VMAS uses springs), with pymunk's overlap correction at
full strength each step: an agent pushing a wall at 0.7 N sits 0.8 cm inside its contact
surface (VMAS: 0.7 cm), two agents pushing each other 1.5 cm (VMAS: 0.7 cm). Bodies left
resting in contact keep pymunk's ``collision_slop`` (1 mm) of overlap, where VMAS's springs
push them apart to just touching; the collision penalty therefore ignores overlaps no
deeper than that slop (see Rewards). The wall boxes are rounded by VMAS's
``LINE_MIN_DIST`` (4/600), where VMAS's box contacts start.

## Action Space
``Discrete(9)`` (stay and eight directions, VMAS >= 1.3.4), ``Discrete(5)`` with
``n_discrete_actions=5``, or ``Box(-1, 1, (2,))`` with ``continuous_actions=True``; the
force is the unit action times 0.7 N (VMAS's ``u_multiplier``) times ``agent_force_scale``.

## Observation Space
``Box(-inf, inf, (6 + 2 * n_passages,), float32)``, 8 by default:

| index | observation |
|---|---|
| 0-1 | own position |
| 2-3 | own velocity |
| 4-5 | own goal position - own position |
| 6 + 2k, 7 + 2k | gap k centre - own position |

Shown context features (``obs_context_features``) are appended.

## Rewards
With ``d_i`` agent ``i``'s distance to its goal, its shaping term is
``s_i = 100 * (d_i,{t-1} - d_i,t)``. Team reward:
``sum_i s_i - 10 * (overlapping agent pairs) - 10 * (overlapping agent-wall-box pairs)``.
``infos[agent]["individual_reward"]`` is the agent's own ``s_i - 10 * (other agents it
overlaps) - 10 * (wall boxes it overlaps)``.

Overlap is VMAS's ``is_overlapping``, computed from positions, less pymunk's resting slop
(``RESTING_OVERLAP`` = 1.1 mm: the 1 mm slop plus 0.1 mm): two agents overlap when their
centres are closer than ``2r - 1.1 mm``; an agent overlaps a box when its centre is inside
the box or closer than ``r + 4/600 - 1.1 mm`` to it. Without that margin every pair left
resting in contact paid -10 a step for ever (five agents huddled and standing still: about
-19,800 over 500 steps, against about -1,100 in VMAS, where the springs part them); an
agent pushing at full force is 7 to 15 mm deep and pays as in VMAS. Contacts shallower
than 1.1 mm while moving go unpenalised here, where VMAS would count them. VMAS's shared mode (``shared_reward=True``)
subtracts the penalties in place from one tensor that it clones after each agent, so
agent ``i`` is paid the shared shaping minus the penalties of agents ``0..i``; here the
penalties are instead counted once for the team, one ``-10`` per overlapping pair, so a
collision of two agents costs the team 10, not 20, whoever is involved.

## Starting State
Formation slots (before rotation): 0 = centre + (0.1, 0), 1 = (0, 0.1), 2 = (-0.1, 0),
3 = (0, -0.1), 4 = centre. Entity ``i`` starts at rest at slot ``i`` of the start
formation centred at ``(start_x, start_y)`` and its goal is slot ``i`` of the goal formation
centred at ``(goal_x, goal_y)``; both formations are rotated by ``formation_angle``.

## Episode End
Terminated when every agent is within ``r / 2`` (0.0167) of its own goal; truncated after
``max_cycles`` (default 500, BenchMARL's) steps.

## Context
| feature | default | train | test | unit |
|---|---|---|---|---|
| gap_index | 9 | {3, ..., 16} | {0, 1, 2} and {17, 18, 19} | wall slot |
| start_x | 0 | [-0.6, 0.6] | [-0.8, -0.6) and (0.6, 0.8] | m |
| start_y | -0.55 | [-0.7, -0.4] | [-0.8, -0.7) and (-0.4, -0.3] | m |
| goal_x | 0 | [-0.6, 0.6] | [-0.8, -0.6) and (0.6, 0.8] | m |
| goal_y | 0.55 | [0.4, 0.7] | [0.3, 0.4) and (0.7, 0.8] | m |
| formation_angle | 0 | [-pi/8, pi/8] | [-pi/4, -pi/8) and (pi/8, pi/4] | rad |
| drag | 0.25 | [0.2, 0.3] | [0.1, 0.2) and (0.3, 0.4] | 1/step |
| agent_force_scale (per agent) | 1 | [0.7, 1.3] | [0.4, 0.7) and (1.3, 1.6] | x |

The bounds of the formation centres are VMAS's sampling ranges (``x`` in ``[-0.8, 0.8]``,
start ``y`` in ``[-0.8, -0.3]``, goal ``y`` in ``[0.3, 0.8]``), which keep every agent of
the formation inside the world and off the wall at any angle; train and test split them.
A rotation by a quarter turn maps the plus onto itself, so ``formation_angle`` in
``[-pi/4, pi/4]`` covers every orientation. With ``n_passages > 1`` only the first gap
follows the train/test split of ``gap_index``.

## Arguments
``n_passages=1`` (1 to 20; with 20 there is no wall), the discrete/continuous switches
above, and every argument of :class:`~cmarl_envs.core.base.CMARLParallelEnv`. VMAS fixes
five agents.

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
from cmarl_envs.physics._shapes import COLLISION_SLOP, LINE_MIN_DIST, circle
from cmarl_envs.physics._task import PhysicsTask, drag_feature, force_scale_feature

N_AGENTS = 5
AGENT_RADIUS = 0.03333
AGENT_SPACING = 0.1  # arm of the plus formation
PASSAGE_LENGTH = 0.103  # one wall box along x
PASSAGE_WIDTH = 0.2  # the wall's thickness along y
N_SLOTS = int((2.0 + 2 * AGENT_RADIUS) // PASSAGE_LENGTH)  # 20 wall boxes
SLOT_X = -1.0 - AGENT_RADIUS + PASSAGE_LENGTH / 2 + PASSAGE_LENGTH * np.arange(N_SLOTS)
BOX_HALF = np.array([PASSAGE_LENGTH / 2, PASSAGE_WIDTH / 2])
WALL_REACH = PASSAGE_WIDTH / 2 + AGENT_RADIUS + LINE_MIN_DIST  # |y| from which no box can be touched
SHAPING_FACTOR = 100.0
COLLISION_REWARD = -10.0
#: Penetration depth an overlap must exceed to be penalised: pymunk's resting slop plus 0.1 mm.
#: Bodies at rest in contact sit exactly ``COLLISION_SLOP`` deep in pymunk, where VMAS's springs
#: leave them just touching (not overlapping); only the depth beyond the slop is VMAS's overlap.
RESTING_OVERLAP = COLLISION_SLOP + 1e-4
#: formation slots 0-4 around the centre, VMAS's order: right, up, left, down, centre.
PLUS = AGENT_SPACING * np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [0.0, 0.0]])


def context_features(n_agents: int = N_AGENTS) -> tuple[ContextFeature, ...]:
    """Passage's context features."""
    quarter = np.pi / 4
    return (
        ContextFeature(
            "gap_index",
            9,
            0,
            N_SLOTS - 1,
            (3, 16),
            unit="slot",
            description="wall slot of the first gap (0 is the leftmost box)",
            integer=True,
        ),
        ContextFeature("start_x", 0.0, -0.8, 0.8, (-0.6, 0.6), unit="m", description="start formation centre, x"),
        ContextFeature("start_y", -0.55, -0.8, -0.3, (-0.7, -0.4), unit="m", description="start formation centre, y"),
        ContextFeature("goal_x", 0.0, -0.8, 0.8, (-0.6, 0.6), unit="m", description="goal formation centre, x"),
        ContextFeature("goal_y", 0.55, 0.3, 0.8, (0.4, 0.7), unit="m", description="goal formation centre, y"),
        ContextFeature(
            "formation_angle",
            0.0,
            -quarter,
            quarter,
            (-quarter / 2, quarter / 2),
            unit="rad",
            description="rotation of the start and goal plus formations",
        ),
        drag_feature(),
        force_scale_feature(n_agents),
    )


def gap_slots(gap_index: int, n_passages: int) -> NDArray[np.int64]:
    """The wall slots left open: the first at ``gap_index``, then every ``N_SLOTS // n_passages``-th."""
    return (gap_index + np.arange(n_passages) * (N_SLOTS // n_passages)) % N_SLOTS


def box_overlaps(pos: NDArray[np.float64], radius: float, margin: float = 0.0) -> NDArray[np.bool_]:
    """``[B, n, N_SLOTS]`` VMAS box-sphere ``is_overlapping`` of every agent with every wall slot.

    The distance from a centre to an axis-aligned box is the norm of how far it sticks out
    of the box per axis (0 inside), so "inside, or closer than ``r + LINE_MIN_DIST`` to the
    perimeter" is one comparison; every box is centred on ``y = 0``. With ``margin > 0`` a
    centre outside the box must be closer than ``r + LINE_MIN_DIST - margin``.
    """
    out_x = np.maximum(np.abs(pos[:, :, 0, None] - SLOT_X) - BOX_HALF[0], 0.0)  # [B, n, S]
    out_y = np.maximum(np.abs(pos[:, :, 1, None]) - BOX_HALF[1], 0.0)  # [B, n, 1]
    return out_x**2 + out_y**2 < (radius + LINE_MIN_DIST - margin) ** 2


def overlap_counts(
    pos: NDArray[np.float64], wall: NDArray[np.bool_], margin: float = RESTING_OVERLAP
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """``([B, n], [B, n])``: how many other agents, and how many wall boxes, each agent overlaps.

    An overlap counts when it is deeper than ``margin`` (by default pymunk's resting slop,
    ``RESTING_OVERLAP``): agents closer than ``2r - margin``, an agent inside a box or closer
    than ``r + LINE_MIN_DIST - margin`` to it. ``margin=0`` is VMAS's ``is_overlapping``.
    ``wall`` ``[B, N_SLOTS]`` says which slots hold a box.
    """
    gap = pos[:, :, None] - pos[:, None]  # [B, n, n, 2]
    touching = np.einsum("bijk,bijk->bij", gap, gap) < (2 * AGENT_RADIUS - margin) ** 2
    n = pos.shape[1]
    touching[:, np.arange(n), np.arange(n)] = False
    wall_hits = np.zeros(pos.shape[:2], np.int64)
    if (np.abs(pos[:, :, 1]) < WALL_REACH).any():
        wall_hits = (box_overlaps(pos, AGENT_RADIUS, margin) & wall[:, None]).sum(axis=2)
    return touching.sum(axis=2), wall_hits


class PassageTask(PhysicsTask):
    """B passage episodes on pymunk."""

    name = "passage"
    default_max_cycles = 500
    force_multiplier = 0.7
    world_bytes = 230_000

    def __init__(
        self, num_envs: int, n_passages: int = 1, continuous_actions: bool = False, n_discrete_actions: int = 9
    ) -> None:
        if not 1 <= check_int("n_passages", n_passages) <= N_SLOTS:
            raise ValueError(f"n_passages={n_passages}: expected 1 to {N_SLOTS} gaps")
        self.n_agents, self.n_passages = N_AGENTS, int(n_passages)
        super().__init__(num_envs, continuous_actions, n_discrete_actions)
        self.obs_dim = 6 + 2 * n_passages
        self.state_dim = self.obs_dim * N_AGENTS
        self.features = context_features()
        self.world = self.physics_engine(num_envs, self._build_world, x_semidim=1.0, y_semidim=1.0)
        self.goal = np.zeros((num_envs, N_AGENTS, 2))
        self.gap_x = np.zeros((num_envs, n_passages))
        self.wall = np.ones((num_envs, N_SLOTS), bool)  # slots that hold a box
        self.prev_dist = np.zeros((num_envs, N_AGENTS))
        self.collisions = np.zeros(num_envs, np.int64)
        self._individual = np.zeros((num_envs, N_AGENTS))
        self._on_goal = np.zeros((num_envs, N_AGENTS), bool)

    def _build_world(self, space: pymunk.Space, static: pymunk.Body) -> list[pymunk.Body]:
        agents = [circle(space, 1.0, AGENT_RADIUS) for _ in range(N_AGENTS)]
        hx, hy = BOX_HALF
        for x in SLOT_X:  # a box in every slot; reset_envs leaves the gaps out
            # VMAS's contacts with a box start LINE_MIN_DIST outside it: a rounded box.
            corners = [(x - hx, -hy), (x + hx, -hy), (x + hx, hy), (x - hx, hy)]
            box = pymunk.Poly(static, corners, radius=LINE_MIN_DIST)
            box.friction = box.elasticity = 0.0
            space.add(box)
        return agents

    def reset_envs(self, env_ids: NDArray[np.int64], contexts: list[dict[str, Any]]) -> None:
        w = self.world
        for b, ctx in zip(env_ids, contexts):
            gaps = gap_slots(ctx["gap_index"], self.n_passages)
            w.reset_env(b)
            self.wall[b] = True
            self.wall[b, gaps] = False
            w.select_static(b, self.wall[b])
            self.gap_x[b] = SLOT_X[gaps]
            c, s = np.cos(ctx["formation_angle"]), np.sin(ctx["formation_angle"])
            slots = PLUS @ np.array([[c, s], [-s, c]])  # [5, 2]: the offsets rotated
            start = np.array([ctx["start_x"], ctx["start_y"]]) + slots
            self.goal[b] = np.array([ctx["goal_x"], ctx["goal_y"]]) + slots
            for i in range(N_AGENTS):
                w.place(b, i, start[i])
            w.drag[b] = ctx["drag"]
            self.force_scale[b] = ctx["agent_force_scale"]
        w.sync(env_ids)
        self.prev_dist[env_ids] = self._goal_distance()[env_ids]
        self.collisions[env_ids] = 0
        self._reward[env_ids] = 0.0
        self._individual[env_ids] = 0.0
        self._on_goal[env_ids] = False

    def step(self, actions: NDArray[Any]) -> None:
        w = self.world
        self.apply_agent_forces(actions)
        w.step()
        dist = self._goal_distance()
        shaping = SHAPING_FACTOR * (self.prev_dist - dist)  # [B, n]
        self.prev_dist = dist
        agent_hits, wall_hits = overlap_counts(w.pos[:, :N_AGENTS], self.wall)  # [B, n] each
        self._individual = shaping + COLLISION_REWARD * (agent_hits + wall_hits)
        contacts = agent_hits.sum(axis=1) // 2 + wall_hits.sum(axis=1)  # [B]: each pair once
        self._reward = shaping.sum(axis=1) + COLLISION_REWARD * contacts
        self.collisions += contacts
        self._on_goal = dist <= AGENT_RADIUS / 2

    def _goal_distance(self) -> NDArray[np.float64]:
        return np.linalg.norm(self.world.pos[:, :N_AGENTS] - self.goal, axis=-1)

    def observations(self) -> NDArray[np.float32]:
        w = self.world
        pos = w.pos[:, :N_AGENTS]
        obs = np.empty((self.num_envs, N_AGENTS, self.obs_dim), np.float32)  # [B, n, 6 + 2P]
        obs[:, :, 0:2] = pos
        obs[:, :, 2:4] = w.vel[:, :N_AGENTS]
        obs[:, :, 4:6] = self.goal - pos
        obs[:, :, 6::2] = self.gap_x[:, None, :] - pos[:, :, 0, None]  # [B, n, P]
        obs[:, :, 7::2] = -pos[:, :, 1, None]  # the gaps are centred on y = 0
        return obs

    def individual_reward(self) -> NDArray[np.float64]:
        return self._individual

    def terminated(self) -> NDArray[np.bool_]:
        return self._on_goal.all(axis=1)

    def episode_stats(self, b: int) -> dict[str, Any]:
        on_goal = int(self._on_goal[b].sum())
        return {"success": on_goal == N_AGENTS, "agents_on_goal": on_goal, "collisions": int(self.collisions[b])}

    def render(self, b: int, labels: list[str]) -> NDArray[np.uint8]:
        from cmarl_envs.physics._draw import draw_world

        goals = [(g, AGENT_RADIUS) for g in self.goal[b]]  # entity j's goal, labelled with j's agent
        return draw_world(self.world, b, N_AGENTS, labels, extent=1.1, goals=goals, goal_labels=labels)


class PassageEnv(CMARLParallelEnv):
    __doc__ = __doc__
    task_class = PassageTask
    metadata = {"render_modes": ["rgb_array"], "name": "passage_v0", "render_fps": 10}
