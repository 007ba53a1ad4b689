"""Episode metrics of a traffic episode (the seed paper's Table 1), defined once.

Benchmarks define these differently (see ``docs/traffic.md``); ours are:

* ``mean_queue``: the time average, over decision steps, of the number of halting
  vehicles (speed < 0.1 m/s) on all signals' incoming lanes; ``mean_queue_per_signal`` is
  it divided by the number of signals;
* ``mean_delay``: SUMO's mean ``timeLoss`` (s) of the trips that finished (the time lost
  to driving below the ideal speed; depart delay excluded);
* ``mean_travel_time``: SUMO's mean trip ``duration`` (arrival - depart, s) of the trips
  that finished;
* ``travel_time_with_unfinished``: finished durations and, for vehicles in the network, the
  time since they entered it, averaged together (from SUMO's insertion: vehicles still
  waiting to enter, and the wait of those that did, are left out);
* ``vehicles_in_network``: vehicles still driving at the end; ``vehicles_waiting_to_enter``:
  vehicles due to depart that SUMO could not insert yet; ``finished_trips``; ``departed``;
* ``teleports``: vehicles SUMO teleported so far (0 unless ``time_to_teleport`` is set
  and ``on_teleport="count"``: by default a teleport raises).

The CityFlow cities (:mod:`cmarl_envs.traffic.city`) add PyTSC's network-wide pair, the
columns of the CAID paper's Table 1 with the travel time above:

* ``network_queue``: the time average, over decision steps, of the halting vehicles on every
  lane of the network (PyTSC's ``n_queued``, CityFlow's lane waiting counts summed);
* ``speed_delay``: the time average of 1 - the mean, over every lane, of the lane's mean
  speed / its speed limit, an empty lane counting as speed 0 (PyTSC's ``mean_delay``;
  dimensionless, in [0, 1]);
* ``cityflow_travel_time``: CityFlow's average travel time (``Engine::getAverageTravelTime``),
  s: over every vehicle due so far, finished or not, the time from its *scheduled* departure
  to its arrival, or to now. Unlike ``travel_time_with_unfinished`` it counts the vehicles
  waiting to enter and the time they waited, as CityFlow does (its vehicles exist, and their
  clock runs, from the flow's time on, in the road's entry buffer).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.traffic._sumo import Simulation

#: the network-wide metrics of the CityFlow cities (``EpisodeMetrics(network=True)``).
NETWORK_METRIC_NAMES = ("network_queue", "speed_delay", "cityflow_travel_time")

METRIC_NAMES = (
    "mean_queue",
    "mean_queue_per_signal",
    "mean_delay",
    "mean_travel_time",
    "travel_time_with_unfinished",
    "finished_trips",
    "departed",
    "vehicles_in_network",
    "vehicles_waiting_to_enter",
    "teleports",
)


class EpisodeMetrics:
    """Accumulates one episode's queue samples; reads trip statistics from SUMO at the end.

    :param n_signals: signals in the network (for the per-signal queue).
    :param network: also report :data:`NETWORK_METRIC_NAMES` (fed by :meth:`add_network`).
    :param scheduled: with ``network``: the scheduled departures (s) of the given vehicle ids,
        for ``cityflow_travel_time``.
    """

    def __init__(
        self,
        n_signals: int,
        network: bool = False,
        scheduled: Callable[[Sequence[str]], NDArray[np.float64]] | None = None,
    ) -> None:
        self.n_signals = n_signals
        self.network = network
        self.scheduled = scheduled
        self.reset()

    def reset(self) -> None:
        """Forget the episode so far."""
        self.queue_sum = 0.0
        self.samples = 0
        self.teleports = 0
        self.network_queue_sum = 0.0
        self.speed_delay_sum = 0.0
        self.network_samples = 0

    def add_queue(self, total_halting: float) -> None:
        """Record one decision step's total halting vehicles."""
        self.queue_sum += total_halting
        self.samples += 1

    def add_network(self, total_halting: float, speed_delay: float) -> None:
        """Record one decision step's halting vehicles on every lane and its speed delay."""
        self.network_queue_sum += total_halting
        self.speed_delay_sum += speed_delay
        self.network_samples += 1

    def summary(self, sim: Simulation | None) -> dict[str, Any]:
        """The metrics of the episode so far (all zero before its first step)."""
        out = self._trip_summary(sim)
        if self.network:
            k = max(self.network_samples, 1)
            out["network_queue"] = self.network_queue_sum / k
            out["speed_delay"] = self.speed_delay_sum / k
        return out

    def _trip_summary(self, sim: Simulation | None) -> dict[str, Any]:
        if sim is None or not sim.started or self.samples == 0:
            counts = ("finished_trips", "departed", "vehicles_in_network", "vehicles_waiting_to_enter", "teleports")
            out: dict[str, Any] = {k: 0 if k in counts else 0.0 for k in METRIC_NAMES}
            if self.network:
                out["cityflow_travel_time"] = 0.0
            return out
        trips = sim.trip_stats()
        finished = int(trips["count"])
        running = sim.running_departures()
        pending = sim.pending_ids()
        now = sim.time
        unfinished_time = float((now - running).sum())
        total = finished + len(running)
        mean_queue = self.queue_sum / self.samples
        out = {
            "mean_queue": mean_queue,
            "mean_queue_per_signal": mean_queue / self.n_signals,
            "mean_delay": trips["timeLoss"] if finished else 0.0,
            "mean_travel_time": trips["duration"] if finished else 0.0,
            "travel_time_with_unfinished": ((trips["duration"] * finished + unfinished_time) / total if total else 0.0),
            "finished_trips": finished,
            "departed": total,
            "vehicles_in_network": len(running),
            "vehicles_waiting_to_enter": len(pending),
            "teleports": self.teleports,
        }
        if self.network:
            out["cityflow_travel_time"] = self._cityflow_travel_time(sim, trips, finished, pending, now)
        return out

    def _cityflow_travel_time(
        self, sim: Simulation, trips: dict[str, float], finished: int, pending: tuple[str, ...], now: float
    ) -> float:
        """CityFlow's average travel time, from the queries :meth:`_trip_summary` made (none more)."""
        if self.scheduled is None:
            raise RuntimeError("cityflow_travel_time needs the scheduled departures: EpisodeMetrics(scheduled=...)")
        unfinished = sim.running_ids() + pending
        # SUMO's duration runs from the insertion; the depart delay is the wait before it
        finished_time = trips["duration"] * finished + trips["totalDepartDelay"]
        unfinished_time = float((now - self.scheduled(unfinished)).sum())
        total = finished + len(unfinished)
        return (finished_time + unfinished_time) / total if total else 0.0
