"""Traffic grid: the signals of a SUMO network cooperate to keep queues short.

## Description
By default a ``rows`` x ``cols`` grid from SUMO's ``netgenerate`` (``block_length``-metre
blocks, ``lanes`` lanes per approach, optionally ``turn_lanes`` dedicated left-turn lanes,
a fringe road behind every border junction), every junction a traffic light and an agent.
Demand is drawn per episode from the context: Poisson arrivals at the boundary entries, a
heavy north-south axis in the morning that becomes a heavy east-west axis in the evening
at the context's switch time, and turn ratios at each junction (see
:mod:`cmarl_envs.traffic.demand`).

**Bring your own network**: ``net_file=`` (any SUMO ``.net.xml``) with ``route_file=``
(its demand, any SUMO route file: vehicles, flows, trips) replaces the grid; every traffic
light with controlled links is an agent. ``route_file=`` alone keeps the generated grid
and replaces the generated demand. With a route file the demand is the file's, and the
only context feature is ``sumo_seed`` (SUMO's ``--seed``: departure lanes and speeds,
driver imperfection, ...).

The simulation is SUMO itself, in-process through libsumo, or over TraCI for a second
live env of the same process (see :mod:`cmarl_envs.traffic._sumo`).

## Action Space
``Discrete(G)``: the index of the next green phase of the signal's program, G the most
greens of any signal (2 on netgenerate grids: north-south, east-west, each with
permissive left turns; 4 with turn lanes: through and protected left per axis). A signal
with fewer greens has its extra actions masked out. Choosing a different green than the
current one shows ``yellow_time`` seconds of yellow on the links that lose their green,
then the new green (``yellow_time`` may equal ``delta_time``, as in PyTSC: the whole step
is yellow and the new green starts with the next step). Decisions every ``delta_time``
seconds; a green must stay at least ``min_green`` seconds, and until then the action mask
allows only the current green (the engine rejects any other action).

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
Chosen by ``reward=``; the team reward is computed after each decision step, and
``infos[agent]["individual_reward"]`` is the same quantity over the agent's own signal:

* ``"queue"`` (default): minus the mean, over incoming lanes, of the lane queue (halting
  vehicles / capacity); in [-1, 0].
* ``"wait"``: the drop of accumulated waiting time since the last decision (sumo-rl's
  ``diff-waiting-time``): W = sum, over the vehicles on the incoming lanes, of the waiting
  time (speed < 0.1 m/s, SUMO's accumulated waiting time over the last 1,000 s) each has
  accumulated on the lane it is on; reward = (W_before - W_after) / (delta_time x the
  incoming lanes' total capacity): waiting seconds removed per second per vehicle slot,
  -1 when every slot is full and halting through the step; positive when long-waiting
  vehicles leave.
* ``"pressure"``: minus |sum over the signal's links (incoming lane -> outgoing lane) of
  (incoming lane density - outgoing lane density)| / number of links, density = vehicles
  / capacity (at most 1); in [-1, 0]. The team reward is the mean over signals.

## Starting State
An empty network at time 0, every signal showing its first green, already free to switch.
SUMO loads the episode at its first step (a reset itself runs no simulation).

## Episode End
Never terminated; truncated after ``max_cycles`` decisions (default 720: 3,600 simulated
seconds at ``delta_time=5``). Generated demand spans ``max_cycles * delta_time`` seconds,
and the switch time is a fraction of that; such an episode may last up to 30 days (its
arrivals are drawn at reset), and any episode must end within SUMO's millisecond clock
(``MAX_SIMULATED_SECONDS``). A route file in which nothing can depart at or after
``begin_time`` is refused (a ``SumoError`` naming it) when the episode loads.

## Context
Generated demand:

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
``env.context_phase`` names the one in force and ``infos[agent]["context_phase_index"]`` gives its index.

With a route file: one feature, ``sumo_seed`` (integer; default 23423, SUMO's own; train
[0, 99999], test [100000, 2147483646]), passed to SUMO as ``--seed``; no schedule.

## Arguments
``rows=4``, ``cols=4``, ``block_length=200`` (m), ``lanes=2``, ``turn_lanes=0``,
``turn_lane_length=None`` (m, the whole block), or ``net_file=`` (then no grid argument);
``route_file=None``; ``begin_time=0`` (s: the simulated time the episode starts at, for a
``route_file`` whose demand starts later); ``reward="queue"`` (``"wait"``, ``"pressure"``); ``delta_time=5``,
``yellow_time=3``, ``min_green=5`` (s); ``time_to_teleport=-1`` (s; SUMO's
``--time-to-teleport``, -1 = never) and ``on_teleport="raise"`` (a teleport raises
:class:`~cmarl_envs.traffic._sumo.TeleportError`; ``"count"``: counted in the metrics'
``teleports``); ``backend="auto"`` (``"libsumo"``, ``"traci"``); and every argument of
:class:`~cmarl_envs.core.base.CMARLParallelEnv`.

## Episode statistics
``infos[agent]["cmarl_episode_<metric>"]`` and ``env.metrics()`` add the metrics of
:mod:`cmarl_envs.traffic.metrics` (mean queue, mean delay, mean travel time, vehicles
still in the network, teleports, ...).

## Version History
* v0: initial release.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.core.base import CMARLParallelEnv
from cmarl_envs.core.cache import share_mode
from cmarl_envs.core.checks import check_bool, check_optional_int, check_real, is_integer, is_real, shown
from cmarl_envs.core.context import ContextFeature
from cmarl_envs.core.task import BatchedTask
from cmarl_envs.traffic import _sumo
from cmarl_envs.traffic.demand import Arrivals, GridRoutes, grid_routes, sample_arrivals
from cmarl_envs.traffic.metrics import EpisodeMetrics
from cmarl_envs.traffic.networks import Network, grid_network, read_network

#: metres of lane one stopped vehicle takes: SUMO's default length 5 m plus min gap 2.5 m.
VEHICLE_SPACE = 7.5
REWARDS = ("queue", "wait", "pressure")
#: SUMO's default ``--seed``.
SUMO_DEFAULT_SEED = 23423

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

#: the features of an episode whose demand is a route file: only SUMO's seed varies.
ROUTE_FILE_FEATURES = (
    ContextFeature(
        "sumo_seed", SUMO_DEFAULT_SEED, 0, 2**31 - 2, (0, 99_999), unit="", integer=True,
        description="SUMO's --seed (departure lanes and speeds, driver imperfection); the demand is the route file's",
    ),
)  # fmt: skip


def context_seed(context: dict[str, Any]) -> int:
    """The SUMO and demand seed of a context: a hash of its feature values."""
    digest = hashlib.sha256(json.dumps(context, sort_keys=True).encode()).hexdigest()
    return int(digest[:8], 16) % (2**31 - 1)


def _expand_split_edges(routes: GridRoutes, network: Network) -> GridRoutes:
    """Routes through edges that netgenerate split (short turn lanes: ``A1A0`` + ``A1A0.150.00``)."""
    splits: dict[str, list[tuple[float, str]]] = {}
    for e, _, _ in network.edges:
        base, dot, offset = e.partition(".")
        if dot:
            splits.setdefault(base, []).append((float(offset), e))
    if not splits:
        return routes
    chain = {base: [base, *(e for _, e in sorted(parts))] for base, parts in splits.items()}
    edges = tuple(tuple(x for e in r for x in chain.get(e, [e])) for r in routes.edges)
    return dataclasses.replace(routes, edges=edges)


#: the latest simulated second an episode may reach: SUMO counts milliseconds, and TraCI
#: passes times as doubles, which hold whole milliseconds exactly up to 2**53.
MAX_SIMULATED_SECONDS = 2**53 // 1000
#: the longest episode with generated demand (30 days): its arrivals are all drawn at reset.
MAX_GENERATED_SECONDS = 30 * 86_400


def path_argument(name: str, value: Any) -> str:
    """``value`` as a ``str`` path: a ``str`` or an ``os.PathLike`` of one (bytes paths refused).

    :raises TypeError: naming the argument, for anything else (``123``, ``b"x.net.xml"``).
    """
    path = os.fspath(value) if isinstance(value, str | os.PathLike) else value
    if not isinstance(path, str):
        raise TypeError(
            f"{name} must be a path (a str or os.PathLike, not bytes), got {shown(value)} ({type(value).__name__})"
        )
    return path


def seconds_argument(name: str, value: Any, low: int) -> int:
    """A whole number of seconds ``>= low`` (``5`` or ``5.0``); inf, NaN, ``2.5`` and non-numbers refused."""
    expected = f"a whole number of seconds >= {low}"
    if not is_real(value):
        raise TypeError(f"{name} must be {expected}, got {shown(value)} ({type(value).__name__})")
    if not (math.isfinite(value) and int(value) == value and value >= low):
        raise ValueError(f"{name} must be {expected}, got {int(value) if is_integer(value) else float(value)}")
    return int(value)


class TrafficGridTask(BatchedTask):
    """One traffic episode on SUMO (``num_envs`` must be 1: one simulation per env)."""

    name = "traffic_grid"
    default_max_cycles = 720
    render_fps = 4

    def __init__(
        self,
        num_envs: int,
        rows: int | None = None,
        cols: int | None = None,
        block_length: float | None = None,
        lanes: int | None = None,
        turn_lanes: int | None = None,
        turn_lane_length: float | None = None,
        net_file: str | os.PathLike | None = None,
        route_file: str | os.PathLike | None = None,
        begin_time: int = 0,
        reward: str = "queue",
        delta_time: int = 5,
        yellow_time: int = 3,
        min_green: int = 5,
        time_to_teleport: float = -1,
        on_teleport: str = "raise",
        backend: str = "auto",
        continuous_actions: bool = False,
    ) -> None:
        super().__init__(num_envs)
        if num_envs != 1:
            raise ValueError(
                f"num_envs={num_envs}: traffic runs one SUMO simulation per env; "
                "vectorise with gymnasium.vector.AsyncVectorEnv (one process each)"
            )
        if check_bool("continuous_actions", continuous_actions):
            raise ValueError("traffic has discrete actions only (the next green phase)")
        rows, cols = check_optional_int("rows", rows, low=1), check_optional_int("cols", cols, low=1)
        lanes = check_optional_int("lanes", lanes, low=1)
        turn_lanes = check_optional_int("turn_lanes", turn_lanes, low=0)
        for key, value in (("block_length", block_length), ("turn_lane_length", turn_lane_length)):
            if value is not None:
                check_real(key, value, low=0.0)
        net_file = None if net_file is None else path_argument("net_file", net_file)
        route_file = None if route_file is None else path_argument("route_file", route_file)
        begin_time = seconds_argument("begin_time", begin_time, 0)
        if begin_time > MAX_SIMULATED_SECONDS:
            raise ValueError(
                f"begin_time must be at most {MAX_SIMULATED_SECONDS} s (SUMO's clock in milliseconds), got {begin_time}"
            )
        self._check_arguments(backend, reward, on_teleport, time_to_teleport, delta_time, yellow_time, min_green)
        grid_args = {
            "rows": rows, "cols": cols, "block_length": block_length, "lanes": lanes,
            "turn_lanes": turn_lanes, "turn_lane_length": turn_lane_length,
        }  # fmt: skip
        self.delta_time, self.yellow_time, self.min_green = int(delta_time), int(yellow_time), int(min_green)
        self.backend = backend
        self.reward_name = reward
        self.time_to_teleport, self.on_teleport = float(time_to_teleport), on_teleport
        if net_file is not None:
            given = [k for k, v in grid_args.items() if v is not None]
            if given:
                raise ValueError(
                    f"net_file replaces the generated grid: drop {given} (build it with "
                    "cmarl_envs.make('traffic_net', net_file=..., route_file=...), not a grid preset)"
                )
            if route_file is None:
                raise ValueError("net_file needs its demand: give route_file= (a SUMO .rou.xml) too")
            self.rows = self.cols = None
            self.network = read_network(net_file)
        else:
            rows, cols = (4 if rows is None else rows), (4 if cols is None else cols)
            if rows > 10 or cols > 26:
                raise ValueError(f"a {rows}x{cols} grid: netgenerate names support up to 10 rows and 26 columns")
            self.rows, self.cols = rows, cols
            self.network = grid_network(
                rows,
                cols,
                200.0 if block_length is None else block_length,
                2 if lanes is None else lanes,
                0 if turn_lanes is None else turn_lanes,
                turn_lane_length,
            )
        if begin_time and route_file is None:
            raise ValueError(
                f"begin_time={begin_time}: the generated demand starts at 0; begin_time is for a route_file "
                "whose demand starts later (e.g. RESCO's cologne scenarios at 25200 s)"
            )
        self.begin_time = int(begin_time)
        if route_file is not None:
            if not os.path.exists(route_file):
                raise FileNotFoundError(f"route_file {route_file!r} does not exist")
            if not os.path.isfile(route_file):
                raise FileNotFoundError(f"route_file {route_file!r} is not a file")
            self.routes: GridRoutes | None = None
            self.route_file = route_file
            self.features = ROUTE_FILE_FEATURES
        else:
            self.routes = _expand_split_edges(grid_routes(self.rows, self.cols), self.network)
            self.route_file = self._route_file()
            self.features = CONTEXT_FEATURES
        self.signals = self.network.signals
        self.tls_ids = [s.id for s in self.signals]
        self._index_lanes()

        self.sim: _sumo.Simulation | None = None
        self._finalizer = None
        self.metrics = EpisodeMetrics(self.n_agents)
        self.context: dict[str, Any] = {}
        self.arrivals: Arrivals | None = None
        self.seed = SUMO_DEFAULT_SEED
        self.horizon_steps = self.default_max_cycles
        self._drawer: Any = None  # the frame drawer, made by the first render()
        self._reset_signals()

    @staticmethod
    def _check_arguments(
        backend: str,
        reward: str,
        on_teleport: str,
        time_to_teleport: float,
        delta_time: int,
        yellow_time: int,
        min_green: int,
    ) -> None:
        if backend not in _sumo.BACKENDS:
            raise ValueError(f"backend={backend!r}: expected one of {_sumo.BACKENDS}")
        if reward not in REWARDS:
            raise ValueError(f"reward={reward!r}: expected one of {REWARDS}")
        if on_teleport not in ("raise", "count"):
            raise ValueError(f"on_teleport={on_teleport!r}: expected 'raise' or 'count'")
        if not (check_real("time_to_teleport", time_to_teleport) == -1 or time_to_teleport > 0):
            raise ValueError(f"time_to_teleport={time_to_teleport!r}: expected -1 (never) or a positive time in s")
        for key, value in (("delta_time", delta_time), ("yellow_time", yellow_time), ("min_green", min_green)):
            seconds_argument(key, value, 1)
        if yellow_time > delta_time:
            raise ValueError(f"yellow_time={yellow_time} must not be longer than delta_time={delta_time}")

    def _index_lanes(self) -> None:
        """Index arrays over the tracked lanes: every incoming lane, then outgoing-only lanes."""
        signals = self.signals
        n = self.n_agents = len(signals)
        self.n_greens = np.array([len(s.greens) for s in signals])
        G = self.n_actions = int(self.n_greens.max())
        L = self.n_lanes_max = max(len(s.lanes) for s in signals)
        self.obs_dim = G + 1 + 2 * L
        self.state_dim = n * self.obs_dim + 1
        #: every signal's incoming lanes, signal after signal (the first tracked lanes).
        self.all_lanes = [lane for s in signals for lane in s.lanes]
        seen = set(self.all_lanes)
        self.out_only_lanes = list(dict.fromkeys(x for s in signals for x in s.out_lanes if x not in seen))
        #: the lanes the simulation counts vehicles on, in this order.
        self.tracked_lanes = self.all_lanes + self.out_only_lanes
        position = {}
        for k, lane in enumerate(self.tracked_lanes):
            position.setdefault(lane, k)
        lengths = {}
        for s in signals:
            lengths.update(zip(s.lanes, s.lane_lengths))
            lengths.update(zip(s.out_lanes, s.out_lane_lengths))
        self.capacity = np.maximum(np.array([lengths[x] for x in self.tracked_lanes]) / VEHICLE_SPACE, 1.0)
        # [n, L] index into tracked_lanes (padding -1)
        self.lane_index = np.full((n, L), -1)
        k = 0
        for i, s in enumerate(signals):
            self.lane_index[i, : len(s.lanes)] = np.arange(k, k + len(s.lanes))
            k += len(s.lanes)
        self.lane_real = self.lane_index >= 0
        self._lane_idx = np.where(self.lane_real, self.lane_index, 0)
        self._lane_cap = self.capacity[self._lane_idx]
        # links: [n, K] incoming / outgoing tracked-lane index; greens: [n, G, K] the link is green
        K = max(max(k for _, _, k in s.links) + 1 for s in signals)
        self.link_in, self.link_out = np.zeros((n, K), np.int64), np.zeros((n, K), np.int64)
        self.link_real = np.zeros((n, K), bool)
        self.green_links = np.zeros((n, G, K), bool)
        for i, s in enumerate(signals):
            for a, b, k in s.links:
                self.link_in[i, k], self.link_out[i, k], self.link_real[i, k] = position[a], position[b], True
            for g, state in enumerate(s.greens):
                self.green_links[i, g, : len(state)] = [c in "Gg" for c in state]
        self.green_links &= self.link_real[:, None, :]
        self.n_links = self.link_real.sum(1)
        # waiting-time reward: incoming lane -> signal; capacity of each signal's incoming lanes
        self.lane_signal = {lane: i for i, s in enumerate(signals) for lane in s.lanes}
        self.signal_capacity = (self._lane_cap * self.lane_real).sum(1)
        self._greens_mask = (np.arange(G)[None] < self.n_greens[:, None]).astype(np.int8)
        self._yellows: dict[tuple[int, int, int], str] = {}

    def _route_file(self) -> str:
        path = Path(self.network.net_file).with_suffix("").with_suffix(".rou.xml")
        if not path.exists():
            fd, tmp = tempfile.mkstemp(suffix=".rou.xml", dir=path.parent)
            os.close(fd)
            self.routes.write(Path(tmp))
            share_mode(tmp)  # readable by the group, as the umask says, not mkstemp's 0600
            os.replace(tmp, path)
        return str(path)

    def _reset_signals(self) -> None:
        n, L = self.n_agents, self.n_lanes_max
        self.green = np.zeros(n, np.int64)
        self.previous_green = self.green
        self.green_elapsed = np.full(n, self.min_green)  # free to switch at the start
        self.time = self.begin_time
        self.loaded = False
        self.next_vehicle = 0
        self.density = np.zeros((n, L))
        self.queue = np.zeros((n, L))
        self.vehicles = np.zeros(len(self.tracked_lanes))  # last counts on the tracked lanes
        self.halting = np.zeros(len(self.tracked_lanes))
        self.waiting = np.zeros(n)  # W per signal ("wait" reward)
        self._vehicle_lane_wait: dict[str, dict[str, float]] = {}
        self._reward = np.zeros(1)
        self._individual = np.zeros((1, n))
        self.teleports = 0
        self.broken = ""  # the error that ended this episode, if one did
        self._mask: NDArray[np.int8] | None = None
        self.metrics.reset()

    # ------------------------------------------------------------------ episode
    @property
    def horizon_steps(self) -> int:
        """Decisions in a full episode: the env's ``max_cycles`` (checked by :func:`check_episode_length`)."""
        return self._horizon_steps

    @horizon_steps.setter
    def horizon_steps(self, steps: int) -> None:
        check_episode_length(self, steps)
        self._horizon_steps = steps

    @property
    def horizon_seconds(self) -> int:
        """Simulated seconds of a full episode."""
        return self.horizon_steps * self.delta_time

    def reset_envs(self, env_ids: NDArray[np.int64], contexts: list[dict[str, Any]]) -> None:
        ctx = contexts[0]
        self.context = dict(ctx)
        if self.routes is None:
            self.seed = int(ctx["sumo_seed"])
        else:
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

    def _describe(self) -> str:
        where = f"{self.rows}x{self.cols} grid" if self.rows is not None else f"net {self.network.net_file}"
        backend = self.sim.backend if self.sim is not None else self.backend
        return f"traffic env ({where}, route file {self.route_file}, {backend} backend)"

    def _fail(self, doing: str, error: BaseException) -> None:
        """Close the simulation (its state is unknown) and raise a :class:`SumoError`."""
        message = f"{self._describe()}: SUMO failed while {doing}: {error}"
        if self.sim is not None and self.sim.error_output():
            message += f" (sumo said: {self.sim.error_output()})"
        self.close()
        self.broken = message
        raise _sumo.SumoError(message) from error

    def _load(self) -> None:
        try:  # before libsumo sees them: a bad net can crash it (see _sumo.check_inputs)
            _sumo.check_inputs(
                self.network.net_file, self.route_file, self.begin_time, departures=self._route_file_departs()
            )
        except _sumo.SumoError as e:
            self._fail("loading the episode", e)
        if self.sim is None:
            self.sim = _sumo.open_simulation(self.backend, self.tracked_lanes)
            self._finalizer = _sumo.release_on_collect(self, self.sim)
        options = ["-n", self.network.net_file, "-r", self.route_file, "--seed", str(self.seed)]
        options += ["--begin", str(self.begin_time)]
        options += ["--time-to-teleport", f"{self.time_to_teleport:g}", *_sumo.BASE_OPTIONS]
        try:
            self.sim.load(options)
            self.sim.set_states(self.tls_ids, [s.greens[0] for s in self.signals])
        except (_sumo.SumoError, *_sumo.SUMO_ERRORS) as e:  # SumoError: a sumo subprocess that did not start
            self._fail("loading the episode", e)
        self.loaded = True

    def _route_file_departs(self) -> bool:
        """Whether the demand is the route file's own vehicles, so that one of them must be able to depart.

        Not with generated demand, nor for a subclass that adds its vehicles itself (it
        overrides :meth:`_insert_vehicles`: its route file may define only routes and types).
        """
        return self.routes is None and type(self)._insert_vehicles is TrafficGridTask._insert_vehicles

    def step(self, actions: NDArray[Any]) -> None:
        if self.broken:
            raise _sumo.SumoError(f"this episode ended in an error; call reset() first ({self.broken})")
        if not self.loaded:
            self._load()
        try:
            self._advance(np.asarray(actions[0], np.int64))
        except _sumo.SUMO_ERRORS as e:
            self._fail(f"stepping from t={self.time} s", e)
        if self.time_to_teleport > 0:
            self._check_teleports()

    def _advance(self, a: NDArray[np.int64]) -> None:
        sim = self.sim
        t0, t1 = self.time, self.time + self.delta_time
        self._insert_vehicles(t1)
        switch = np.flatnonzero(a != self.green)
        if len(switch):
            ids = [self.tls_ids[i] for i in switch]
            sim.set_states(ids, [self._yellow(i, self.green[i], a[i]) for i in switch])
            sim.run_until(t0 + self.yellow_time)
            sim.set_states(ids, [self.signals[i].greens[a[i]] for i in switch])
        sim.run_until(t1)
        changed = a != self.green
        self.previous_green = self.green  # what render() shows as cleared through yellow
        self.green_elapsed = np.where(changed, self.delta_time - self.yellow_time, self.green_elapsed + self.delta_time)
        self.green = a
        self.time = t1
        self._mask = None
        veh, halt = sim.lane_counts()
        self.vehicles, self.halting = veh, halt
        idx, real, cap = self._lane_idx, self.lane_real, self._lane_cap
        self.density = np.where(real, np.minimum(veh[idx] / cap, 1.0), 0.0)
        self.queue = np.where(real, np.minimum(halt[idx] / cap, 1.0), 0.0)
        n_in = len(self.all_lanes)
        self.metrics.add_queue(float(halt[:n_in].sum()))
        if self.reward_name == "queue":
            own = (self.queue * real).sum(1) / real.sum(1)
            self._individual = -own[None]
            self._reward = np.array([-self.queue[real].mean()])
        elif self.reward_name == "pressure":
            rho = np.minimum(veh / self.capacity, 1.0)
            link = np.where(self.link_real, rho[self.link_in] - rho[self.link_out], 0.0)
            own = -np.abs(link.sum(1)) / self.n_links
            self._individual = own[None]
            self._reward = np.array([own.mean()])
        else:
            before = self.waiting
            self.waiting = self._accumulated_waiting(sim.vehicle_waiting())
            scale = self.delta_time * self.signal_capacity
            self._individual = ((before - self.waiting) / scale)[None]
            self._reward = np.array([(before.sum() - self.waiting.sum()) / scale.sum()])

    def _insert_vehicles(self, t1: float) -> None:
        """Schedule the generated vehicles departing before ``t1`` (a route file's SUMO inserts itself)."""
        if self.routes is None:
            return
        arr = self.arrivals
        stop = int(np.searchsorted(arr.depart, t1, side="left"))
        k = np.arange(self.next_vehicle, stop)
        if len(k):
            self.sim.add_vehicles(
                [f"v{j}" for j in k], [self.routes.route_ids[r] for r in arr.route[k]], arr.depart[k].tolist()
            )
        self.next_vehicle = stop

    def _accumulated_waiting(self, results: dict[str, dict[int, Any]]) -> NDArray[np.float64]:
        """W per signal: the waiting time each vehicle on its incoming lanes accumulated on that lane.

        A vehicle's accumulated waiting time is apportioned to the lanes it waited on (as
        sumo-rl does), so waiting at an earlier signal is not counted again at the next.
        """
        lane_var, wait_var = _sumo._VEHICLE_VARS
        old, new = self._vehicle_lane_wait, {}
        signal_of = self.lane_signal
        w = np.zeros(self.n_agents)
        for v, r in results.items():
            shares = old.get(v)
            if shares is None:
                shares = {}
            new[v] = shares
            lane = r[lane_var]
            i = signal_of.get(lane)
            if i is None:
                continue
            share = r[wait_var] - (sum(shares.values()) - shares.get(lane, 0.0))
            shares[lane] = share
            w[i] += share
        self._vehicle_lane_wait = new
        return w

    def _check_teleports(self) -> None:
        try:
            total = self.sim.teleports()
        except _sumo.SUMO_ERRORS as e:
            self._fail("reading the teleport count", e)
        new, self.teleports = total - self.teleports, total
        self.metrics.teleports = total
        if new and self.on_teleport == "raise":
            message = (
                f"{self._describe()}: {new} vehicle(s) teleported between t={self.time - self.delta_time} "
                f"and t={self.time} s (time_to_teleport={self.time_to_teleport:g} s): the network jammed. "
                "Pass on_teleport='count' to count teleports in the metrics instead, or "
                "time_to_teleport=-1 to never teleport"
            )
            self.broken = message
            raise _sumo.TeleportError(message)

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
        clock = np.array([[(self.time - self.begin_time) / self.horizon_seconds]], np.float32)
        return np.concatenate([self.by_agent(obs).reshape(1, -1), clock], axis=1)

    def team_reward(self) -> NDArray[np.float64]:
        return self._reward

    def individual_reward(self) -> NDArray[np.float64]:
        return self._individual

    def terminated(self) -> NDArray[np.bool_]:
        return np.zeros(1, bool)

    def action_mask(self) -> NDArray[np.int8]:
        if self._mask is None:  # once per step (the engine, the infos and controllers all ask)
            mask = self._greens_mask.copy()
            held = self.green_elapsed < self.min_green
            mask[held] = 0
            mask[held, self.green[held]] = 1
            self._mask = mask[None]
        return self._mask.copy()

    def _yellow(self, i: int, g: int, h: int) -> str:
        """Signal ``i``'s transition state from green ``g`` to green ``h`` (cached)."""
        key = (i, int(g), int(h))
        state = self._yellows.get(key)
        if state is None:
            state = self._yellows[key] = self.signals[i].yellow(int(g), int(h))
        return state

    def green_pressure(self) -> NDArray[np.float64]:
        """``[n, G]`` max-pressure of each green: sum over its green links of (incoming - outgoing
        lane vehicles), from the last step's counts; ``-inf`` for padded greens."""
        veh = self.vehicles
        link = np.where(self.link_real, veh[self.link_in] - veh[self.link_out], 0.0)
        out = (self.green_links * link[:, None, :]).sum(2)
        out[np.arange(self.n_actions)[None] >= self.n_greens[:, None]] = -np.inf
        return out

    def episode_stats(self, b: int) -> dict[str, Any]:
        try:
            return self.metrics.summary(self.sim if self.loaded else None)
        except _sumo.SUMO_ERRORS as e:
            self._fail("reading the episode metrics", e)

    def schedule(self, context: dict[str, Any]) -> list[dict[str, Any]] | None:
        if self.routes is None:
            return None
        evening = int(round(context["switch_time"] * self.horizon_steps))
        return [{"name": "morning", "start": 0}, {"name": "evening", "start": evening}]

    # ---------------------------------------------------------------- rendering
    def render(self, b: int, labels: list[str]) -> NDArray[np.uint8]:
        """Lanes by queue, vehicles, each approach's signal state, a caption (:mod:`cmarl_envs.traffic.draw`)."""
        from cmarl_envs.traffic.draw import TrafficDrawer, caption_lines

        if self._drawer is None:  # made at the first frame: nothing of it exists without rendering
            self._drawer = TrafficDrawer(self.network)
        if self.loaded:
            try:
                states = self.sim.signal_states(self.tls_ids)
                vehicles = self.sim.vehicle_places()
            except _sumo.SUMO_ERRORS as e:
                self._fail("reading the state to render", e)
        else:  # before the first step: what _load will set, an empty network
            states = [s.greens[0] for s in self.signals]
            vehicles = ([], np.zeros(0), np.zeros(0))
        stepped = self.time > self.begin_time
        yellow = [
            self._yellow(i, self.previous_green[i], self.green[i])
            if stepped and self.previous_green[i] != self.green[i]
            else None
            for i in range(self.n_agents)
        ]
        queue = dict(zip(self.tracked_lanes, np.minimum(self.halting / self.capacity, 1.0).tolist()))
        step = (self.time - self.begin_time) // self.delta_time
        schedule = self.schedule(self.context) if self.context else None
        phase = None if schedule is None else [p["name"] for p in schedule if step >= p["start"]][-1]
        name = f"traffic_grid{self.rows}x{self.cols}" if self.rows is not None else "traffic_net"
        n_in = len(self.all_lanes)
        caption = caption_lines(
            name, self.time, step, self.horizon_steps, phase, len(vehicles[0]), int(self.halting[:n_in].sum()),
            self._drawer.map_size[0],
        )  # fmt: skip
        return self._drawer.draw(queue, states, yellow, vehicles, labels, caption)

    def close(self) -> None:
        if self.sim is not None:
            self.sim.close()
            if self._finalizer is not None:
                self._finalizer.detach()
            self.sim, self._finalizer, self.loaded = None, None, False


def check_episode_length(task: TrafficGridTask, max_cycles: int) -> None:
    """Refuse a ``max_cycles`` whose episode SUMO's clock (or, for generated demand, memory) cannot hold."""
    seconds = max_cycles * task.delta_time
    if task.begin_time + seconds > MAX_SIMULATED_SECONDS:
        raise ValueError(
            f"max_cycles must be at most {(MAX_SIMULATED_SECONDS - task.begin_time) // task.delta_time} "
            f"(episodes end by {MAX_SIMULATED_SECONDS} s, SUMO's clock in milliseconds, at "
            f"begin_time={task.begin_time} and delta_time={task.delta_time} s), got {max_cycles}"
        )
    if task.routes is not None and seconds > MAX_GENERATED_SECONDS:
        raise ValueError(
            f"max_cycles must be at most {MAX_GENERATED_SECONDS // task.delta_time} with generated demand "
            f"(30 days at delta_time={task.delta_time} s: each episode's arrivals are drawn at reset), got {max_cycles}"
        )


class TrafficGridEnv(CMARLParallelEnv):
    __doc__ = __doc__
    task_class = TrafficGridTask
    metadata = {"render_modes": ["rgb_array"], "name": "traffic_grid_v0", "render_fps": 4}

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        task = self.task
        task.horizon_steps = self.max_cycles  # the demand and the switch span the episode (checked there)
        name = f"traffic_grid{task.rows}x{task.cols}_v0" if task.rows is not None else "traffic_net_v0"
        self.metadata = {**type(self).metadata, "name": name}
