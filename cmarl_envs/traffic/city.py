"""Traffic city: signal control on a real CityFlow dataset (Jinan, Hangzhou, New York, or yours) in SUMO.

## Description
The CAID paper's Table 1 scenarios, as PyTSC runs them on CityFlow: **Jinan** (3 x 4 = 12
signals, 6,295 vehicles in the hour), **Hangzhou** (4 x 4 = 16 signals, 2,983 vehicles)
and **New York** (a 16 x 1 arterial, 16 signals, 6,831 vehicles), with their real road
networks and real (camera-recorded) flows, converted to SUMO by
:mod:`cmarl_envs.traffic.cityflow`. ``traffic_cityflow`` takes any CityFlow dataset:
``roadnet_file=`` and ``flow_file=`` (JSON, or gzip-compressed ``.json.gz``).

Each episode draws its flow from the context, as PyTSC randomises flows per episode: every
vehicle of the flow file departs at its recorded time moved by a whole number of seconds
drawn from ``[-time_jitter, time_jitter]`` (PyTSC's ``randomize_flows``: +-5 s), clipped to
the hour, and the demand can be thinned or thickened (``demand_scale``). The draws come
from ``flow_seed``, so ``env.context`` says exactly which flow an episode saw.

With ``switch=True`` the family's morning/evening switch applies here too: a vehicle
departing after the context's ``switch_time`` drives its route backwards (the opposite
roads in reverse order; a route without an opposite stays as it is), so that the evening's
heavy directions are the morning's reversed.

The signals, actions, observations and rewards are the traffic family's
(:mod:`cmarl_envs.traffic.grid`); what differs from PyTSC is listed below.

## Action Space
``Discrete(8)``: PyTSC's ``phase_selection`` over the source's eight green phases (the
CityFlow light phases that let more than right turns go, in file order); a switch shows
``yellow_time`` = 5 s of yellow (the source's clearance phase lasts 5 s) on the links that
lose their green. With ``delta_time=5`` the switching step is all yellow and the new green
holds for at least ``min_green=5`` s: PyTSC's ``yellow_time``, ``min_green_time`` and
``delta_time``. Unlike CityFlow's clearance, links green before and after the switch stay
green through it.

## Observation Space
The family's: the current green (one-hot over 8), the minimum-green flag, and each incoming
lane's density and queue (halting vehicles / lane capacity). PyTSC's default observation is
a position matrix (10 cells of 7.5 m per incoming lane, occupancy and speed): not the
same; ours needs no query per vehicle per step.

## Rewards
The family's ``reward="queue"`` (default): minus the mean incoming-lane queue (halting
vehicles / capacity). PyTSC's ``queue_length`` reward (the one its Jinan and Hangzhou configs
name) is minus the number of halting vehicles, plus a 0.01 penalty per phase change and
0.9-discounted neighbours' terms for local rewards: the same quantity up to the per-lane
normalisation, without the flicker penalty.

## Episode End
Truncated after ``max_cycles`` decisions (default 720: the flow file's hour at
``delta_time=5``, as CoLight, PressLight and LibSignal run these datasets).

``continuing=True`` runs PyTSC's episodes instead (the CAID paper's setting): one
simulation of ``sim_length`` seconds (3,600) is cut into episodes of ``max_cycles``
decisions (PyTSC's 360 s: ``max_cycles=72``), each going on from where the last one
stopped, signals and vehicles included; the next episode's context is the running
simulation's (a new flow, and a new simulation from an empty network, come when the hour
is over or when a context with another flow is given). ``infos[agent]["cmarl_episode_window"]``
is the episode's slice of the hour (0 to 9), the state's clock is the hour's, and SUMO's
trip statistics (the travel times) count from the start of the hour, as CityFlow's average
travel time does in PyTSC. An episode after the first of its hour depends on the actions of
the episodes before it, so a pinned context replays the hour, not one slice of it.

## Context

| feature | default | train | test | unit |
|---|---|---|---|---|
| flow_seed | 0 | [0, 99999] | [100000, 2147483646] | the draw of departure offsets (and demand) |
| time_jitter | 5 | [0, 10] | (10, 60] | s: the largest departure offset |
| demand_scale | 1 | [0.9, 1.1] | [0.5, 0.9) and (1.1, 1.5] | share of the file's vehicles |
| switch_time (``switch=True``) | 0.5 | [0.35, 0.65] | [0.1, 0.35) and (0.65, 0.9] | fraction of the episode |

SUMO's ``--seed`` comes from a hash of the context, so an episode is a pure function of its
context and the actions.

## Episode statistics
The family's metrics (:mod:`cmarl_envs.traffic.metrics`) and PyTSC's two network-wide ones,
the columns of the paper's Table 1: ``network_queue`` (halting vehicles on every lane of the
network, PyTSC's ``n_queued``) and ``speed_delay`` (1 - the mean over every lane of the lane's
mean speed / its speed limit, an empty lane counting 0 speed: PyTSC's dimensionless
``mean_delay``), each averaged over the episode's decision steps; and Table 1's travel time,
CityFlow's average travel time, ``cityflow_travel_time``: every vehicle due so far, from its
scheduled departure, those still waiting to enter the network included (the family's
``travel_time_with_unfinished`` counts from SUMO's insertion and leaves those out).

## Arguments
``city`` (``"jinan_3x4"``, ``"hangzhou_4x4"``, ``"newyork_16x1"``; set by the task name) or
``roadnet_file=`` with ``flow_file=`` (``traffic_cityflow`` with neither is Jinan);
``switch=False``; ``continuing=False`` and ``sim_length=3600`` (s); and every argument
of :class:`~cmarl_envs.traffic.grid.TrafficGridTask` but the grid's and ``route_file``
(``delta_time=5``, ``yellow_time=5``, ``min_green=5`` here).

## Version History
* v0: initial release.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.core.base import CMARLParallelEnv
from cmarl_envs.core.checks import check_bool, check_int
from cmarl_envs.core.context import ContextFeature
from cmarl_envs.traffic.cityflow import CityFlowScenario, convert_cityflow
from cmarl_envs.traffic.datasets import CITIES, dataset_files
from cmarl_envs.traffic.grid import CONTEXT_FEATURES, TrafficGridTask, context_seed

CITY_FEATURES = (
    ContextFeature(
        "flow_seed", 0, 0, 2**31 - 2, (0, 99_999), unit="", integer=True,
        description="the seed of the episode's departure offsets and demand draws",
    ),
    ContextFeature(
        "time_jitter", 5.0, 0.0, 60.0, (0.0, 10.0), unit="s",
        description="each departure moves by a whole number of seconds in [-j, j], j = round(time_jitter)",
    ),
    ContextFeature(
        "demand_scale", 1.0, 0.5, 1.5, (0.9, 1.1), unit="fraction",
        description="expected share of the flow file's vehicles that drive (above 1: copies)",
    ),
)  # fmt: skip
SWITCH_FEATURE = next(f for f in CONTEXT_FEATURES if f.name == "switch_time")


class TrafficCityTask(TrafficGridTask):
    """One episode of a CityFlow dataset in SUMO (``num_envs`` must be 1)."""

    name = "traffic_city"

    def __init__(
        self,
        num_envs: int,
        city: str | None = None,
        roadnet_file: str | os.PathLike | None = None,
        flow_file: str | os.PathLike | None = None,
        switch: bool = False,
        continuing: bool = False,
        sim_length: int = 3600,
        delta_time: int = 5,
        yellow_time: int = 5,
        min_green: int = 5,
        **kwargs: Any,
    ) -> None:
        grid_only = ("rows", "cols", "block_length", "lanes", "turn_lanes", "turn_lane_length", "net_file")
        for key in (*grid_only, "route_file"):
            if key in kwargs:
                raise TypeError(f"{key}= is not an argument of a CityFlow city (the dataset is its network and demand)")
        #: the city the task name stands for (``None`` for ``traffic_cityflow``, which defaults to Jinan)
        self.preset = city
        if city is None and roadnet_file is None and flow_file is None:
            city = "jinan_3x4"  # traffic_cityflow without files: Jinan, as traffic_net has its demo
        if city is not None:
            if roadnet_file is not None or flow_file is not None:
                raise ValueError(f"city={city!r} names its own files: drop roadnet_file= and flow_file=")
            if city not in CITIES:
                raise ValueError(f"city={city!r}: expected one of {sorted(CITIES)}")
            roadnet_file, flow_file = dataset_files(city)
        elif roadnet_file is None or flow_file is None:
            raise ValueError(
                "traffic_cityflow needs both roadnet_file= and flow_file= (a CityFlow road network and flow JSON), "
                f"or city= one of {sorted(CITIES)}"
            )
        self.city = city
        self.scenario: CityFlowScenario = convert_cityflow(roadnet_file, flow_file)
        self.switch = check_bool("switch", switch)
        self.continuing = check_bool("continuing", continuing)
        self.sim_length = check_int("sim_length", sim_length, low=1)
        if self.switch and self.continuing:
            raise ValueError("switch=True with continuing=True is not supported: the switch is set per episode")
        super().__init__(
            num_envs,
            net_file=self.scenario.net_file,
            route_file=self.scenario.route_file,
            delta_time=delta_time,
            yellow_time=yellow_time,
            min_green=min_green,
            **kwargs,
        )
        self.demand = self.scenario.demand
        self.metrics.network = True  # PyTSC's network-wide queue and delay, Table 1's columns
        self.metrics.scheduled = self._scheduled_departures
        self.features = CITY_FEATURES + ((SWITCH_FEATURE,) if self.switch else ())
        self.flow: tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]] | None = None
        self._all_lanes_limit: NDArray[np.float64] | None = None
        #: with ``continuing=True``: the running simulation's flow features, and this episode's slice of it
        self._hour: dict[str, Any] | None = None
        self.window = 0
        self._ids: list[str] = []  # of the running flow's vehicles, and their scheduled departures by id
        self._due: dict[str, float] = {}

    def _hour_running(self) -> bool:
        """Whether a continuing simulation has time left for another episode."""
        return self.continuing and self.loaded and self.time + self.horizon_seconds <= self.begin_time + self.sim_length

    def sample_context(
        self, rng: np.random.Generator, distribution: str, partial: dict[str, Any]
    ) -> dict[str, Any] | None:
        # a continuing simulation keeps its flow: the next episode's context is the running one's
        if self._hour_running() and not any(f.name in partial for f in self.features):
            return dict(self._hour)
        return None

    def reset_envs(self, env_ids: NDArray[np.int64], contexts: list[dict[str, Any]]) -> None:
        ctx = contexts[0]
        if self.continuing and self.sim_length % self.horizon_seconds:
            raise ValueError(
                f"continuing=True: sim_length={self.sim_length} s must be a whole number of episodes of "
                f"max_cycles x delta_time = {self.horizon_seconds} s"
            )
        flow = {f.name: ctx[f.name] for f in self.features}
        if self._hour_running() and flow == self._hour:
            self.context = dict(ctx)  # the same flow; a new agent permutation
            self.window += 1
            self.metrics.reset()  # the episode's own queue and delay; SUMO's trip statistics span the hour
            return
        self._hour, self.window = flow, 0
        self.context = dict(ctx)
        self.seed = context_seed(ctx)
        rng = np.random.default_rng(int(ctx["flow_seed"]))
        depart, route, vtype = self.demand.draw(rng, ctx["time_jitter"], ctx["demand_scale"])
        if self.switch:
            late = depart >= ctx["switch_time"] * self.horizon_seconds
            back = self.demand.reverse[route]
            route = np.where(late & (back >= 0), back, route)
        self.flow = (depart, route, vtype)
        self._ids = [f"v{j}" for j in range(len(depart))]  # vehicle j of the hour's draw
        self._due = dict(zip(self._ids, depart.tolist()))
        self._reset_signals()

    def _insert_vehicles(self, t1: float) -> None:
        depart, route, vtype = self.flow
        stop = int(np.searchsorted(depart, t1, side="left"))
        k = np.arange(self.next_vehicle, stop)
        if len(k):
            ids, types = self.demand.route_ids, self.demand.type_ids
            self.sim.add_vehicles(
                self._ids[self.next_vehicle : stop],
                [ids[r] for r in route[k]],
                depart[k].tolist(),
                [types[t] for t in vtype[k]],
            )
        self.next_vehicle = stop

    def _scheduled_departures(self, ids: tuple[str, ...]) -> NDArray[np.float64]:
        """The flow's departure times of vehicles ``ids`` (``v<j>``: the ``j``-th of this hour's draw)."""
        return np.fromiter(map(self._due.__getitem__, ids), float, len(ids))  # every step: no per-id Python

    def _advance(self, a: NDArray[np.int64]) -> None:
        super()._advance(a)
        if self._all_lanes_limit is None:
            self._all_lanes_limit = self.sim.lane_speed_limits()
        speed = np.where(self.vehicles > 0, self.sim.lane_mean_speeds(), 0.0)
        self.metrics.add_network(float(self.halting.sum()), float(1.0 - (speed / self._all_lanes_limit).mean()))

    def _load(self) -> None:
        super()._load()
        self._all_lanes_limit = None

    def state(self, observations: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
        out = super().state(observations)
        if self.continuing:  # the clock of the simulation's hour, not of the episode's slice
            out[:, -1] = (self.time - self.begin_time) / self.sim_length
        return out

    def episode_stats(self, b: int) -> dict[str, Any]:
        return {**super().episode_stats(b), "window": self.window}

    def schedule(self, context: dict[str, Any]) -> list[dict[str, Any]] | None:
        if not self.switch:
            return None
        evening = int(round(context["switch_time"] * self.horizon_steps))
        return [{"name": "morning", "start": 0}, {"name": "evening", "start": evening}]

    def _describe(self) -> str:
        what = self.city or f"CityFlow dataset {self.scenario.sources}"
        backend = self.sim.backend if self.sim is not None else self.backend
        return f"traffic env ({what}, net {self.network.net_file}, {backend} backend)"


class TrafficCityEnv(CMARLParallelEnv):
    __doc__ = __doc__
    task_class = TrafficCityTask
    metadata = {"render_modes": ["rgb_array"], "name": "traffic_cityflow_v0", "render_fps": 4}

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        task = self.task
        task.horizon_steps = self.max_cycles
        name = f"traffic_{task.preset}_v0" if task.preset is not None else "traffic_cityflow_v0"
        self.metadata = {**type(self).metadata, "name": name}
