"""Episode metrics of a traffic episode (the seed paper's Table 1), defined once.

Benchmarks define these differently (see ``docs/traffic.md``); ours are:

* ``mean_queue``: the time average, over decision steps, of the number of halting
  vehicles (speed < 0.1 m/s) on all signals' incoming lanes; ``mean_queue_per_signal`` is
  it divided by the number of signals;
* ``mean_delay``: SUMO's mean ``timeLoss`` (s) of the trips that finished (the time lost
  to driving below the ideal speed; depart delay excluded);
* ``mean_travel_time``: SUMO's mean trip ``duration`` (arrival - depart, s) of the trips
  that finished;
* ``travel_time_with_unfinished``: CityFlow's average travel time: finished durations and,
  for vehicles still in the network, the time since their departure, averaged together;
* ``vehicles_in_network``: vehicles still driving at the end; ``vehicles_waiting_to_enter``:
  vehicles due to depart that SUMO could not insert yet; ``finished_trips``; ``departed``;
* ``teleports``: vehicles SUMO teleported so far (0 unless ``time_to_teleport`` is set
  and ``on_teleport="count"``: by default a teleport raises).
"""

from __future__ import annotations

from typing import Any

from cmarl_envs.traffic._sumo import Simulation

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
    """

    def __init__(self, n_signals: int) -> None:
        self.n_signals = n_signals
        self.reset()

    def reset(self) -> None:
        """Forget the episode so far."""
        self.queue_sum = 0.0
        self.samples = 0
        self.teleports = 0

    def add_queue(self, total_halting: float) -> None:
        """Record one decision step's total halting vehicles."""
        self.queue_sum += total_halting
        self.samples += 1

    def summary(self, sim: Simulation | None) -> dict[str, Any]:
        """The metrics of the episode so far (all zero before its first step)."""
        if sim is None or not sim.started or self.samples == 0:
            counts = ("finished_trips", "departed", "vehicles_in_network", "vehicles_waiting_to_enter", "teleports")
            return {k: 0 if k in counts else 0.0 for k in METRIC_NAMES}
        trips = sim.trip_stats()
        finished = int(trips["count"])
        running = sim.running_departures()
        now = sim.time
        unfinished_time = float((now - running).sum())
        total = finished + len(running)
        mean_queue = self.queue_sum / self.samples
        return {
            "mean_queue": mean_queue,
            "mean_queue_per_signal": mean_queue / self.n_signals,
            "mean_delay": trips["timeLoss"] if finished else 0.0,
            "mean_travel_time": trips["duration"] if finished else 0.0,
            "travel_time_with_unfinished": ((trips["duration"] * finished + unfinished_time) / total if total else 0.0),
            "finished_trips": finished,
            "departed": total,
            "vehicles_in_network": len(running),
            "vehicles_waiting_to_enter": sim.pending_count(),
            "teleports": self.teleports,
        }
