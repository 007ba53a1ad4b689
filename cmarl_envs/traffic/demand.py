"""Demand on a netgenerate grid: the route set, and one episode's Poisson arrivals.

A vehicle enters at a boundary edge and drives straight; at each junction, until it has
turned once, it turns left with probability ``left`` and right with probability
``right``; after its turn it drives straight out of the grid. Each origin therefore has
a finite route set (straight through, or one turn at its k-th junction) with known
probabilities, and the turn ratios are exact.

Arrivals are a Poisson process of ``rate`` vehicles per hour per boundary entry. A
vehicle departing before the switch time enters on the morning's heavy axis
(north-south: the ``bottom``/``top`` fringes) with probability ``heavy_share`` and on the
other axis otherwise; after the switch the axes trade places (east-west is heavy). Within
an axis the entry is uniform.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

#: heading -> (d_col, d_row); left and right turns of each heading.
_STEP = {"N": (0, 1), "S": (0, -1), "E": (1, 0), "W": (-1, 0)}
_LEFT = {"N": "W", "W": "S", "S": "E", "E": "N"}
_RIGHT = {v: k for k, v in _LEFT.items()}


def _node(c: int, r: int) -> str:
    return f"{chr(65 + c)}{r}"


@dataclass(frozen=True)
class GridRoutes:
    """Every route of a ``rows`` x ``cols`` grid, grouped by origin.

    :param origins: boundary entry edges' origin nodes (``bottom0``, ...), NS axis first.
    :param ns: ``ns[o]`` whether origin ``o`` is on the north-south axis.
    :param route_ids: every route id; ``routes[o]`` are the indices of origin ``o``'s.
    :param edges: each route's edge list.
    :param turns: each route's ``(junction index of the turn or -1, "L"/"R"/"")``.
    """

    origins: tuple[str, ...]
    ns: NDArray[np.bool_]
    route_ids: tuple[str, ...]
    edges: tuple[tuple[str, ...], ...]
    routes: tuple[tuple[int, ...], ...]
    turns: tuple[tuple[int, str], ...]

    def write(self, path: Path) -> None:
        """Write the routes as a SUMO route file (no vehicles)."""
        lines = ["<routes>"]
        lines += [f'    <route id="{rid}" edges="{" ".join(e)}"/>' for rid, e in zip(self.route_ids, self.edges)]
        lines.append("</routes>")
        path.write_text("\n".join(lines) + "\n")

    def probabilities(self, o: int, left: float, right: float) -> NDArray[np.float64]:
        """Probabilities of origin ``o``'s routes for the given turn ratios."""
        keep = 1.0 - left - right
        n_junctions = (len(self.routes[o]) - 1) // 2  # straight through, or L/R at each junction
        p = []
        for r in self.routes[o]:
            k, d = self.turns[r]
            if d == "":
                p.append(keep**n_junctions)
            else:
                p.append(keep**k * (left if d == "L" else right))
        return np.array(p)


def grid_routes(rows: int, cols: int) -> GridRoutes:
    """The route set of a netgenerate grid (see the module docstring)."""
    starts = [(f"bottom{c}", c, 0, "N") for c in range(cols)] + [(f"top{c}", c, rows - 1, "S") for c in range(cols)]
    starts += [(f"left{r}", 0, r, "E") for r in range(rows)] + [(f"right{r}", cols - 1, r, "W") for r in range(rows)]

    def drive(c: int, r: int, heading: str) -> list[str]:
        # nodes from (c, r) straight on to the fringe node behind the border
        nodes = []
        while 0 <= c < cols and 0 <= r < rows:
            nodes.append(_node(c, r))
            dc, dr = _STEP[heading]
            c, r = c + dc, r + dr
        exit_name = {"N": f"top{c}", "S": f"bottom{c}", "E": f"right{r}", "W": f"left{r}"}[heading]
        return [*nodes, exit_name]

    route_ids, edges, routes, turns = [], [], [], []
    for origin, c, r, heading in starts:
        straight = drive(c, r, heading)[:-1]
        mine = []
        variants: list[tuple[int, str, list[str]]] = [(-1, "", drive(c, r, heading))]
        for k, _ in enumerate(straight):
            dc, dr = _STEP[heading]
            cc, rr = c + k * dc, r + k * dr
            for d, new in (("L", _LEFT[heading]), ("R", _RIGHT[heading])):
                ndc, ndr = _STEP[new]
                variants.append((k, d, [*straight[: k + 1], *drive(cc + ndc, rr + ndr, new)]))
        for k, d, nodes in variants:
            path = [origin, *nodes]
            mine.append(len(route_ids))
            route_ids.append(f"{origin}_{'s' if d == '' else f'{k}{d}'}")
            edges.append(tuple(a + b for a, b in zip(path, path[1:])))
            turns.append((k, d))
        routes.append(tuple(mine))
    ns = np.array([s[0].startswith(("bottom", "top")) for s in starts])
    return GridRoutes(tuple(s[0] for s in starts), ns, tuple(route_ids), tuple(edges), tuple(routes), tuple(turns))


@dataclass(frozen=True)
class Arrivals:
    """One episode's vehicles: departure times (s, sorted), route indices, and entry axis."""

    depart: NDArray[np.float64]
    route: NDArray[np.int64]
    ns: NDArray[np.bool_]


def sample_arrivals(
    routes: GridRoutes,
    rng: np.random.Generator,
    horizon: float,
    rate: float,
    heavy_share: float,
    left: float,
    right: float,
    switch: float,
) -> Arrivals:
    """Poisson arrivals over ``[0, horizon)`` seconds (see the module docstring).

    :param rate: vehicles per hour per boundary entry.
    :param heavy_share: share of arrivals on the heavy axis (NS before ``switch``, EW after).
    :param left: left-turn probability at each junction before the first turn.
    :param right: right-turn probability at each junction before the first turn.
    :param switch: the morning/evening switch time, seconds.
    """
    n_origins = len(routes.origins)
    n = rng.poisson(rate * n_origins * horizon / 3600.0)
    depart = np.sort(rng.uniform(0.0, horizon, size=n))
    morning = depart < switch
    on_heavy = rng.random(n) < heavy_share
    ns = np.where(morning, on_heavy, ~on_heavy)
    ns_origins, ew_origins = np.flatnonzero(routes.ns), np.flatnonzero(~routes.ns)
    u = rng.random(n)
    origin = np.where(
        ns,
        ns_origins[np.minimum((u * len(ns_origins)).astype(int), len(ns_origins) - 1)],
        ew_origins[np.minimum((u * len(ew_origins)).astype(int), len(ew_origins) - 1)],
    )
    route = np.empty(n, np.int64)
    v = rng.random(n)
    for o in range(n_origins):
        sel = origin == o
        if not sel.any():
            continue
        cum = np.cumsum(routes.probabilities(o, left, right))
        idx = np.minimum(np.searchsorted(cum / cum[-1], v[sel], side="right"), len(cum) - 1)
        route[sel] = np.asarray(routes.routes[o])[idx]
    return Arrivals(depart, route, ns)
