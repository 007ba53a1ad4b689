"""The scenario table and SMACv2's procedural generators (unit types, start positions).

A scenario is a race and two team sizes. Each episode draws the ally types (SMACv2's
``weighted_teams``), mirrors them for the enemy, and places both teams by a layout:
0 = SMACv2's "reflect", 1 = "surrounded" (the ``"train"`` split, one half each); 2 = "corners" (the teams in
opposite corners) and 3 = "flanks" (the allies in the middle, the enemies split between
the left and right edges), the layouts of the ``"test"`` split. Start positions are derived from
the integer ``layout_seed`` so that a context pins them exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.skirmish.units import EXCEPTION_TYPES, RACES

MAP_SIZE = 32.0
TRAIN_TYPE_PROBS = (0.45, 0.45, 0.10)  # SMACv2 Table 3, per race slot
REFLECT, SURROUNDED, CORNERS, FLANKS = 0, 1, 2, 3
LAYOUTS = ("reflect", "surrounded", "corners", "flanks")
LAYOUT_SEED_TRAIN = 2**30 - 1  # train draws layout_seed in [0, 2**30 - 1], test above
LAYOUT_SEED_MAX = 2**31 - 1


@dataclass(frozen=True)
class Scenario:
    """A race and team sizes."""

    race: str
    n_allies: int
    n_enemies: int

    @property
    def name(self) -> str:
        return f"{self.race}_{self.n_allies}_vs_{self.n_enemies}"


#: the twelve scenarios of the seed paper's Table 3.
SCENARIOS: MappingProxyType[str, Scenario] = MappingProxyType(
    {s.name: s for s in (Scenario(race, a, e) for race in RACES for a, e in ((5, 5), (5, 6), (10, 10), (10, 11)))}
)


def draw_team(rng: np.random.Generator, n: int, choices: NDArray[np.int64], probs: NDArray[np.float64]) -> list[int]:
    """``n`` i.i.d. types from ``choices`` with ``probs``, redrawn while all are exception types."""
    while True:
        team = rng.choice(choices, size=n, p=probs)
        if not all(int(t) in EXCEPTION_TYPES for t in team):
            return [int(t) for t in team]


def type_distribution(race: str, distribution: str) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The global type indices and probabilities of a split.

    ``"train"``: the race's own three types at 0.45/0.45/0.1. ``"test"``: the six types of
    the other two races, uniformly (mixed-race teams, which train never produces).
    """
    k = RACES.index(race)
    if distribution == "train":
        return np.arange(3 * k, 3 * k + 3), np.array(TRAIN_TYPE_PROBS)
    others = np.array([t for t in range(9) if t // 3 != k])
    return others, np.full(6, 1 / 6)


def draw_types(rng: np.random.Generator, scenario: Scenario, distribution: str, allies: list[int] | None):
    """``(ally_types, enemy_types)``: enemies mirror the allies, extras drawn the same way."""
    choices, probs = type_distribution(scenario.race, distribution)
    if allies is None:
        allies = draw_team(rng, scenario.n_allies, choices, probs)
    extra = scenario.n_enemies - len(allies)
    enemies = list(allies[: scenario.n_enemies]) + (
        [int(t) for t in rng.choice(choices, size=extra, p=probs)] if extra > 0 else []
    )
    return allies, enemies


def start_positions(layout: int, layout_seed: int, n_allies: int, n_enemies: int):
    """``(ally_pos [n_allies, 2], enemy_pos [n_enemies, 2])`` of a layout, a function of the seed."""
    rng = np.random.default_rng(layout_seed)
    half = MAP_SIZE / 2
    if layout == REFLECT:
        allies = np.stack([rng.uniform(0, half - 1, n_allies), rng.uniform(0, MAP_SIZE, n_allies)], 1)
        m = min(n_allies, n_enemies)
        mirrored = np.stack([MAP_SIZE - allies[:m, 0], allies[:m, 1]], 1)
        extra = np.stack([rng.uniform(half, MAP_SIZE, n_enemies - m), rng.uniform(0, MAP_SIZE, n_enemies - m)], 1)
        return allies, np.concatenate([mirrored, extra])
    if layout == SURROUNDED:
        # SC2 de-overlaps units spawned at one point; a +-1 jitter stands in for it.
        allies = half + rng.uniform(-1, 1, (n_allies, 2))
        n_groups = int(rng.integers(1, 5))
        sizes = rng.multinomial(n_enemies, np.full(n_groups, 1 / n_groups))
        corners = np.array([[0, 0], [0, MAP_SIZE], [MAP_SIZE, MAP_SIZE], [MAP_SIZE, 0]])
        diagonals = rng.choice(4, size=n_groups, replace=False)
        points = []
        for d, size in zip(diagonals, sizes):
            corner = corners[d]
            near = half + 2 * np.sign(corner - half)  # the centre moved 2 toward the corner
            t = rng.uniform()
            points.append(np.tile(t * near + (1 - t) * corner, (size, 1)))
        enemies = np.concatenate(points) + rng.uniform(-0.5, 0.5, (n_enemies, 2))
        return allies, enemies
    if layout == CORNERS:
        corner = int(rng.integers(4))
        lo = np.array([[2, 2], [2, 24], [24, 24], [24, 2]], float)
        allies = lo[corner] + rng.uniform(0, 6, (n_allies, 2))
        enemies = lo[(corner + 2) % 4] + rng.uniform(0, 6, (n_enemies, 2))
        return allies, enemies
    if layout == FLANKS:
        allies = np.stack([rng.uniform(12, 20, n_allies), rng.uniform(4, 28, n_allies)], 1)
        x = np.where(np.arange(n_enemies) % 2 == 0, rng.uniform(0, 4, n_enemies), rng.uniform(28, 32, n_enemies))
        return allies, np.stack([x, rng.uniform(0, MAP_SIZE, n_enemies)], 1)
    raise ValueError(f"layout={layout}: expected one of {dict(enumerate(LAYOUTS))}")
