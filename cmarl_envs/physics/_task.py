"""What the five physics tasks share: action decoding and the world's arrays.

Discrete actions follow VMAS: ``Discrete(9)`` (VMAS >= 1.3.4) decodes ``a`` as
``(a // 3, a % 3)`` per axis with ``0 -> 0, 1 -> -u, 2 -> +u``, so 0 is "stay" and the
other eight are the axis and diagonal directions; ``Discrete(5)`` (VMAS <= 1.3.3, MPE) is
stay, -x, +x, -y, +y. Continuous actions are ``Box(-1, 1, (2,))``. Either way the force
is the unit action times the task's force multiplier (VMAS's ``u_range * u_multiplier``).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.core.checks import check_bool, check_int
from cmarl_envs.core.context import ContextFeature
from cmarl_envs.core.memory import check_fits
from cmarl_envs.core.task import BatchedTask
from cmarl_envs.physics._pymunk import PhysicsBatch

_DISCRETE_9 = np.array([[x, y] for x in (0.0, -1.0, 1.0) for y in (0.0, -1.0, 1.0)])
_DISCRETE_5 = np.array([[0.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
ACTION_TABLES = {9: _DISCRETE_9, 5: _DISCRETE_5}
#: bytes per agent of an env's arrays, and per pair of colliding bodies in chipmunk's index.
AGENT_BYTES, PAIR_BYTES = 1_500, 50


class PhysicsTask(BatchedTask):
    """A physics task: agents are the first ``n_agents`` bodies, driven by forces.

    :param num_envs: B.
    :param continuous_actions: ``Box(-1, 1, (2,))`` actions instead of discrete ones.
    :param n_discrete_actions: 9 (VMAS's default) or 5.
    """

    #: VMAS's ``u_range * u_multiplier``: the largest force per axis, in newtons.
    force_multiplier: float = 1.0
    #: bytes of one env at the default sizes: its pymunk space (chipmunk's pools) and arrays,
    #: measured over 2,000 envs after a step and rounded down (:mod:`cmarl_envs.core.memory`).
    world_bytes: ClassVar[float] = 150_000
    #: the engine the task's world runs on (tests swap in the reference engine).
    physics_engine: ClassVar[type] = PhysicsBatch

    def __init__(self, num_envs: int, continuous_actions: bool = False, n_discrete_actions: int = 9) -> None:
        super().__init__(num_envs)
        # Before any space is built: pymunk dies with SIGSEGV where memory runs out.
        self.bytes_per_env = self.memory_per_env()
        check_fits(self.num_envs, self.bytes_per_env, self.size_arguments())
        continuous_actions = check_bool("continuous_actions", continuous_actions)
        if check_int("n_discrete_actions", n_discrete_actions) not in ACTION_TABLES:
            raise ValueError(f"n_discrete_actions={n_discrete_actions}: expected 9 (VMAS) or 5 (MPE-style)")
        self.continuous_actions = bool(continuous_actions)
        self.continuous_shape = (2,) if continuous_actions else None
        self.n_actions = int(n_discrete_actions)
        self._table = ACTION_TABLES[self.n_actions]
        #: per-agent force scale ``[B, n]`` (a context feature in some tasks).
        self.force_scale = np.ones((num_envs, self.n_agents))
        #: the last step's team reward ``[B]``, written by the task's ``step``.
        self._reward = np.zeros(num_envs)

    def colliding_bodies(self) -> int:
        """How many bodies of one world collide with each other (the agents and two others by default)."""
        return self.n_agents + 2

    def memory_per_env(self) -> float:
        """An estimate of one env's bytes, from the sizes set before ``PhysicsTask.__init__``.

        Chipmunk's spatial index keeps a record for every pair of overlapping shapes, and the
        bodies of a world all start at the origin until the first reset places them, so a world
        takes memory in the square of its colliding bodies (about 50 bytes a pair, measured up
        to 4,000 agents), besides about 1.5 kB per agent for the arrays.
        """
        return self.world_bytes + AGENT_BYTES * self.n_agents + PAIR_BYTES * self.colliding_bodies() ** 2

    def size_arguments(self) -> str:
        """The size arguments, as a refusal of the size names them."""
        return f"n_agents={self.n_agents}"

    def team_reward(self) -> NDArray[np.float64]:
        return self._reward

    def apply_agent_forces(self, actions: NDArray[np.generic]) -> None:
        """Hold the ``[B, n, 2]`` forces of entity-order ``actions`` on the agents (the world's first
        ``n_agents`` bodies), written in place."""
        unit = actions.astype(np.float64) if self.continuous_actions else self._table[actions]
        np.multiply(
            unit, (self.force_multiplier * self.force_scale)[..., None], out=self.world.force[:, : self.n_agents]
        )


def force_scale_feature(n_agents: int) -> ContextFeature:
    """Per-agent actuator strength: each agent's force is multiplied by its entry."""
    return ContextFeature(
        "agent_force_scale",
        1.0,
        0.4,
        1.6,
        (0.7, 1.3),
        unit="x",
        description="per-agent multiplier on the agent's force",
        size=n_agents,
        per_agent=True,
    )


def drag_feature() -> ContextFeature:
    """Fraction of every body's velocity lost per step (VMAS's world drag, 0.25)."""
    return ContextFeature(
        "drag", 0.25, 0.1, 0.4, (0.2, 0.3), unit="1/step", description="velocity lost per step by every body"
    )
