"""Traffic grid: the signals of a SUMO grid cooperate to keep queues short.

## Description
A ``rows`` x ``cols`` grid from SUMO's ``netgenerate`` (``block_length``-metre blocks,
``lanes`` lanes per approach, a fringe road behind every border junction), every
junction a traffic light and an agent. Demand is drawn per episode from the context:
Poisson arrivals at the boundary entries, a heavy north-south axis in the morning that
becomes a heavy east-west axis in the evening at the context's switch time, and turn
ratios at each junction (see :mod:`cmarl_envs.traffic.demand`). The simulation is SUMO
itself, in-process through libsumo, or over TraCI for a second live env of the same
process (see :mod:`cmarl_envs.traffic._sumo`).

## Action Space
``Discrete(G)``: the index of the next green phase of the signal's program (G = 2 on
netgenerate grids: north-south, east-west, each with permissive left turns). Choosing a
different green than the current one shows ``yellow_time`` seconds of yellow on the links
that lose their green, then the new green. Decisions every ``delta_time`` seconds; a green
must stay at least ``min_green`` seconds, and until then the action mask allows only the
current green (the engine rejects any other action).

## Observation Space
``Box(-inf, inf, (G + 1 + 2L,), float32)``, values in [0, 1], with L the most incoming
lanes of any signal (8 on a 2-lane grid; shorter signals are zero-padded):

| index | observation |
|---|---|
| 0 .. G-1 | current green, one-hot |
| G | 1 once the current green has lasted ``min_green`` seconds |
| G+1 .. G+L | per incoming lane: vehicles / capacity, capacity = length / 7.5 m |
| G+L+1 .. G+2L | per incoming lane: halting vehicles (speed < 0.1 m/s) / capacity |

The global state is every agent's observation (by name) and the time as a fraction of the
episode.

## Rewards
Team reward: minus the mean, over every signal's incoming lanes, of the lane's queue
(halting vehicles / capacity), after each decision step: in [-1, 0].
``infos[agent]["individual_reward"]``: the same mean over the agent's own lanes.

## Starting State
An empty network at time 0, every signal showing its first green, already free to switch.
SUMO loads the episode at its first step (a reset itself runs no simulation).

## Episode End
Never terminated; truncated after ``max_cycles`` decisions (default 720: 3,600 simulated
seconds at ``delta_time=5``). The demand is generated for ``max_cycles * delta_time``
seconds, and the switch time is a fraction of that.

## Context
| feature | default | train | test | unit |
|---|---|---|---|---|
| arrival_rate | 100 | [60, 140] | [20, 60) and (140, 250] | vehicles/h per boundary entry |
| heavy_share | 0.7 | [0.6, 0.8] | [0.5, 0.6) and (0.8, 0.95] | share of arrivals on the heavy axis |
| left_turn | 0.1 | [0.05, 0.15] | [0, 0.05) and (0.15, 0.3] | probability per junction |
| right_turn | 0.1 | [0.05, 0.15] | [0, 0.05) and (0.15, 0.3] | probability per junction |
| switch_time | 0.5 | [0.35, 0.65] | [0.1, 0.35) and (0.65, 0.9] | fraction of the episode |

SUMO's ``--seed`` and the arrival draws both come from a hash of the context, so an
episode is a pure function of its context and the actions (and ``reset(seed=s)`` fixes
the context). ``env.context["schedule"]`` lists the morning and evening phases in steps;
``infos[agent]["context_phase"]`` names the one in force.

## Arguments
``rows=4``, ``cols=4``, ``block_length=200`` (m), ``lanes=2``, ``delta_time=5``,
``yellow_time=3``, ``min_green=5`` (s), ``backend="auto"`` (``"libsumo"``, ``"traci"``),
and every argument of :class:`~cmarl_envs.core.base.CMARLParallelEnv`.

## Episode statistics
``infos[agent]["episode"]`` and ``env.metrics()`` add the metrics of
:mod:`cmarl_envs.traffic.metrics` (mean queue, mean delay, mean travel time, vehicles
still in the network, ...).

## Version History
* v0: initial release.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.core.base import CMARLParallelEnv
from cmarl_envs.core.context import ContextFeature
from cmarl_envs.core.task import BatchedTask
from cmarl_envs.traffic import _sumo
from cmarl_envs.traffic.demand import Arrivals, grid_routes, sample_arrivals
from cmarl_envs.traffic.metrics import EpisodeMetrics
from cmarl_envs.traffic.networks import grid_network

#: metres of lane one stopped vehicle takes: SUMO's default length 5 m plus min gap 2.5 m.
VEHICLE_SPACE = 7.5
PHASE_COLORS = [(40, 160, 60), (40, 90, 200), (200, 120, 30), (150, 50, 160)]

CONTEXT_FEATURES = (
    ContextFeature(
        "arrival_rate", 100.0, 20.0, 250.0, (60.0, 140.0), unit="veh/h per entry",
        description="Poisson arrival rate at each boundary entry",
    ),
    ContextFeature(
        "heavy_share", 0.7, 0.5, 0.95, (0.6, 0.8), unit="fraction",
        description="share of arrivals on the heavy axis (north-south in the morning, east-west after)",
    ),
    ContextFeature(
        "left_turn", 0.1, 0.0, 0.3, (0.05, 0.15), unit="probability",
        description="left-turn probability at each junction before a vehicle's first turn",
    ),
    ContextFeature(
        "right_turn", 0.1, 0.0, 0.3, (0.05, 0.15), unit="probability",
        description="right-turn probability at each junction before a vehicle's first turn",
    ),
    ContextFeature(
        "switch_time", 0.5, 0.1, 0.9, (0.35, 0.65), unit="fraction of the episode",
        description="when the morning regime gives way to the evening regime",
    ),
)  # fmt: skip


def context_seed(context: dict[str, Any]) -> int:
    """The SUMO and demand seed of a context: a hash of its feature values."""
    digest = hashlib.sha256(json.dumps(context, sort_keys=True).encode()).hexdigest()
    return int(digest[:8], 16) % (2**31 - 1)


class TrafficGridTask(BatchedTask):
    """One traffic-grid episode on SUMO (``num_envs`` must be 1: one simulation per env)."""

    name = "traffic_grid"
    default_max_cycles = 720
    render_fps = 4

    def __init__(
        self,
        num_envs: int,
        rows: int = 4,
        cols: int = 4,
        block_length: float = 200.0,
        lanes: int = 2,
        delta_time: int = 5,
        yellow_time: int = 3,
        min_green: int = 5,
        backend: str = "auto",
        continuous_actions: bool = False,
    ) -> None:
        super().__init__(num_envs)
        if num_envs != 1:
            raise ValueError(
                f"num_envs={num_envs}: traffic runs one SUMO simulation per env; "
                "vectorise with gymnasium.vector.AsyncVectorEnv (one process each)"
            )
        if continuous_actions:
            raise ValueError("traffic has discrete actions only (the next green phase)")
        if backend not in _sumo.BACKENDS:
            raise ValueError(f"backend={backend!r}: expected one of {_sumo.BACKENDS}")
        for key, value in (("delta_time", delta_time), ("yellow_time", yellow_time), ("min_green", min_green)):
            if int(value) != value or value < 1:
                raise ValueError(f"{key}={value!r}: expected a positive whole number of seconds")
        if yellow_time >= delta_time:
            raise ValueError(f"yellow_time={yellow_time} must be shorter than delta_time={delta_time}")
        if rows > 10 or cols > 26:
            raise ValueError(f"a {rows}x{cols} grid: netgenerate names support up to 10 rows and 26 columns")
        self.rows, self.cols = rows, cols
        self.delta_time, self.yellow_time, self.min_green = int(delta_time), int(yellow_time), int(min_green)
        self.backend = backend
        self.network = grid_network(rows, cols, block_length, lanes)
        self.routes = grid_routes(rows, cols)
        self.route_file = self._route_file()
        self.signals = self.network.signals
        self.tls_ids = [s.id for s in self.signals]
        self.features = CONTEXT_FEATURES

        n = self.n_agents = len(self.signals)
        self.n_greens = np.array([len(s.greens) for s in self.signals])
        G = self.n_actions = int(self.n_greens.max())
        L = max(len(s.lanes) for s in self.signals)
        self.n_lanes_max = L
        self.obs_dim = G + 1 + 2 * L
        self.state_dim = n * self.obs_dim + 1
        all_lanes = [lane for s in self.signals for lane in s.lanes]
        self.all_lanes = all_lanes
        # [n, L] index into all_lanes (padding points at a zero-capacity dummy, -1)
        self.lane_index = np.full((n, L), -1)
        k = 0
        for i, s in enumerate(self.signals):
            self.lane_index[i, : len(s.lanes)] = np.arange(k, k + len(s.lanes))
            k += len(s.lanes)
        self.lane_real = self.lane_index >= 0
        lengths = np.array([x for s in self.signals for x in s.lane_lengths])
        self.capacity = np.maximum(lengths / VEHICLE_SPACE, 1.0)
        self.horizon_steps = self.default_max_cycles

        self.sim: _sumo.Simulation | None = None
        self._finalizer = None
        self.metrics = EpisodeMetrics(n)
        self.context: dict[str, Any] = {}
        self.arrivals: Arrivals | None = None
        self._reset_signals()

    def _route_file(self) -> str:
        path = Path(self.network.net_file).with_suffix("").with_suffix(".rou.xml")
        if not path.exists():
            fd, tmp = tempfile.mkstemp(suffix=".rou.xml", dir=path.parent)
            os.close(fd)
            self.routes.write(Path(tmp))
            os.replace(tmp, path)
        return str(path)

    def _reset_signals(self) -> None:
        n, L = self.n_agents, self.n_lanes_max
        self.green = np.zeros(n, np.int64)
        self.green_elapsed = np.full(n, self.min_green)  # free to switch at the start
        self.time = 0
        self.loaded = False
        self.next_vehicle = 0
        self.density = np.zeros((n, L))
        self.queue = np.zeros((n, L))
        self._reward = np.zeros(1)
        self.metrics.reset()

    # ------------------------------------------------------------------ episode
    @property
    def horizon_seconds(self) -> int:
        """Simulated seconds of a full episode."""
        return self.horizon_steps * self.delta_time

    def reset_envs(self, env_ids: NDArray[np.int64], contexts: list[dict[str, Any]]) -> None:
        ctx = contexts[0]
        self.context = dict(ctx)
        self.seed = context_seed(ctx)
        self.arrivals = sample_arrivals(
            self.routes,
            np.random.default_rng(self.seed),
            float(self.horizon_seconds),
            ctx["arrival_rate"],
            ctx["heavy_share"],
            ctx["left_turn"],
            ctx["right_turn"],
            ctx["switch_time"] * self.horizon_seconds,
        )
        self._reset_signals()

    def _load(self) -> None:
        if self.sim is None:
            self.sim = _sumo.open_simulation(self.backend, self.all_lanes)
            self._finalizer = _sumo.release_on_collect(self, self.sim)
        options = ["-n", self.network.net_file, "-r", self.route_file, "--seed", str(self.seed), *_sumo.BASE_OPTIONS]
        self.sim.load(options)
        self.sim.set_states(self.tls_ids, [s.greens[0] for s in self.signals])
        self.loaded = True

    def step(self, actions: NDArray[Any]) -> None:
        if not self.loaded:
            self._load()
        sim, arr = self.sim, self.arrivals
        a = np.asarray(actions[0], np.int64)
        t0, t1 = self.time, self.time + self.delta_time
        stop = int(np.searchsorted(arr.depart, t1, side="left"))
        k = np.arange(self.next_vehicle, stop)
        if len(k):
            sim.add_vehicles(
                [f"v{j}" for j in k], [self.routes.route_ids[r] for r in arr.route[k]], arr.depart[k].tolist()
            )
        self.next_vehicle = stop
        switch = np.flatnonzero(a != self.green)
        if len(switch):
            ids = [self.tls_ids[i] for i in switch]
            sim.set_states(ids, [self.signals[i].yellow(self.green[i], a[i]) for i in switch])
            sim.run_until(t0 + self.yellow_time)
            sim.set_states(ids, [self.signals[i].greens[a[i]] for i in switch])
        sim.run_until(t1)
        changed = a != self.green
        self.green_elapsed = np.where(changed, self.delta_time - self.yellow_time, self.green_elapsed + self.delta_time)
        self.green = a
        self.time = t1
        veh, halt = sim.lane_counts()
        idx = np.where(self.lane_real, self.lane_index, 0)
        cap = self.capacity[idx]
        self.density = np.where(self.lane_real, np.minimum(veh[idx] / cap, 1.0), 0.0)
        self.queue = np.where(self.lane_real, np.minimum(halt[idx] / cap, 1.0), 0.0)
        self._reward = np.array([-self.queue[self.lane_real].mean()])
        self.metrics.add_queue(float(halt.sum()))

    # -------------------------------------------------------------- observation
    def observations(self) -> NDArray[np.float32]:
        n, G = self.n_agents, self.n_actions
        phase = np.zeros((n, G))
        phase[np.arange(n), self.green] = 1.0
        free = (self.green_elapsed >= self.min_green).astype(float)[:, None]
        obs = np.concatenate([phase, free, self.density, self.queue], axis=1)
        return obs[None].astype(np.float32)

    def state(self, observations: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
        obs = self.observations() if observations is None else observations
        clock = np.array([[self.time / self.horizon_seconds]], np.float32)
        return np.concatenate([self.by_agent(obs).reshape(1, -1), clock], axis=1)

    def team_reward(self) -> NDArray[np.float64]:
        return self._reward

    def individual_reward(self) -> NDArray[np.float64]:
        own = (self.queue * self.lane_real).sum(1) / self.lane_real.sum(1)
        return -own[None]

    def terminated(self) -> NDArray[np.bool_]:
        return np.zeros(1, bool)

    def action_mask(self) -> NDArray[np.int8]:
        G = self.n_actions
        mask = (np.arange(G)[None] < self.n_greens[:, None]).astype(np.int8)
        held = self.green_elapsed < self.min_green
        mask[held] = 0
        mask[held, self.green[held]] = 1
        return mask[None]

    def episode_stats(self, b: int) -> dict[str, Any]:
        return self.metrics.summary(self.sim if self.loaded else None)

    def schedule(self, context: dict[str, Any]) -> list[dict[str, Any]]:
        evening = int(round(context["switch_time"] * self.horizon_steps))
        return [{"name": "morning", "start": 0}, {"name": "evening", "start": evening}]

    # ---------------------------------------------------------------- rendering
    def render(self, b: int, labels: list[str]) -> NDArray[np.uint8]:
        from cmarl_envs.core.render import Canvas

        pts = np.array([p for _, a, z in self.network.edges for p in (a, z)])
        lo, hi = pts.min(0), pts.max(0)
        canvas = Canvas(extent=float((hi - lo).max()) / 2 * 1.05, center=tuple((lo + hi) / 2))
        for _, a, z in self.network.edges:
            canvas.segment(a, z, 8.0, (170, 170, 170))
        for i, s in enumerate(self.signals):
            for j, lane in enumerate(s.lanes):
                q = self.queue[i, j]
                if q <= 0:
                    continue
                edge = lane.rsplit("_", 1)[0]
                start = next(a for e, a, _ in self.network.edges if e == edge)
                end = np.asarray(s.xy)
                tail = end + (np.asarray(start) - end) * q
                canvas.segment(end, tail, 6.0, (210, 40, 40))
            color = PHASE_COLORS[int(self.green[i]) % len(PHASE_COLORS)]
            canvas.circle(s.xy, 14.0, color, outline=(0, 0, 0), label=labels[i])
        return canvas.frame()

    def close(self) -> None:
        if self.sim is not None:
            self.sim.close()
            if self._finalizer is not None:
                self._finalizer.detach()
            self.sim, self._finalizer, self.loaded = None, None, False


class TrafficGridEnv(CMARLParallelEnv):
    __doc__ = __doc__
    task_class = TrafficGridTask
    metadata = {"render_modes": ["rgb_array"], "name": "traffic_grid_v0", "render_fps": 4}

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        task = self.task
        task.horizon_steps = self.max_cycles  # the demand and the switch span the episode
        self.metadata = {**type(self).metadata, "name": f"traffic_grid{task.rows}x{task.cols}_v0"}
