"""The one place that talks to SUMO: libsumo in-process, or TraCI to a private ``sumo``.

libsumo holds **one** simulation per process, and a second ``libsumo.start`` silently
replaces the first. :func:`open_simulation` therefore hands the in-process libsumo slot
to one live env at a time and gives every further env a :class:`TraciSimulation`: the
same SUMO build in a ``sumo`` subprocess of its own, driven over TraCI (slower per call,
identical results for the same ``--seed``). Closing a simulation (or garbage-collecting
its owner) frees the slot or ends the subprocess.

Backends, chosen by the env's ``backend`` argument:

* ``"auto"`` (default): libsumo if the slot is free, else TraCI;
* ``"libsumo"``: libsumo, or a ``RuntimeError`` if another live env holds it;
* ``"traci"``: always a private ``sumo`` subprocess.

Every error SUMO reports (``libsumo.TraCIException``, ``FatalTraCIError``, a ``sumo``
subprocess that died) reaches the caller as a :class:`SumoError`, a ``RuntimeError`` that
says which env and which operation failed (the task wraps its calls with :data:`SUMO_ERRORS`).
"""

from __future__ import annotations

import contextlib
import gzip
import hashlib
import io
import itertools
import math
import os
import subprocess
import tempfile
import weakref
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from typing import Any

import libsumo
import numpy as np
import sumo
import traci
from numpy.typing import NDArray

BACKENDS = ("auto", "libsumo", "traci")
#: command-line options every simulation gets (quiet; tripinfo aggregates; waiting time
#: accumulated over 1,000 s, as sumo-rl); the task adds ``--time-to-teleport``.
BASE_OPTIONS = (
    "--no-step-log",
    "true",
    "--no-warnings",
    "true",
    "--duration-log.disable",
    "true",
    "--waiting-time-memory",
    "1000",
    "--tripinfo-output",
    os.devnull,
)
_LANE_VARS = (traci.constants.LAST_STEP_VEHICLE_NUMBER, traci.constants.LAST_STEP_VEHICLE_HALTING_NUMBER)
_VEHICLE_VARS = (traci.constants.VAR_LANE_ID, traci.constants.VAR_ACCUMULATED_WAITING_TIME)


def _sumo_errors() -> tuple[type[BaseException], ...]:
    """Every class libsumo and TraCI raise on a failure.

    Importing libsumo rebinds ``traci.exceptions.TraCIException`` to libsumo's class, while
    TraCI's own modules keep the class they imported: collect them all.
    """
    import traci.connection
    import traci.main

    found = [ConnectionError]
    for module in (libsumo, traci, traci.exceptions, traci.main, traci.connection):
        for name in ("TraCIException", "FatalTraCIError"):
            cls = getattr(module, name, None)
            if isinstance(cls, type) and issubclass(cls, BaseException):
                found.append(cls)
    return tuple(dict.fromkeys(found))


#: the exceptions through which libsumo and TraCI report a failure.
SUMO_ERRORS = _sumo_errors()


class SumoError(RuntimeError):
    """SUMO failed (a bad input file, a dead ``sumo`` process, a rejected command)."""


class TeleportError(SumoError):
    """A vehicle was teleported (``time_to_teleport`` enabled, ``on_teleport="raise"``)."""


try:  # libsumo's compiled getters, without its Python wrappers
    _libsumo_lane_vehicles = libsumo._libsumo.lane_getLastStepVehicleNumber
    _libsumo_lane_halting = libsumo._libsumo.lane_getLastStepHaltingNumber
    _libsumo_lane_speed = libsumo._libsumo.lane_getLastStepMeanSpeed
except AttributeError:  # another libsumo layout
    _libsumo_lane_vehicles = libsumo.lane.getLastStepVehicleNumber
    _libsumo_lane_halting = libsumo.lane.getLastStepHaltingNumber
    _libsumo_lane_speed = libsumo.lane.getLastStepMeanSpeed
_labels = itertools.count()
_libsumo_owner: list[Any] = [None, 0]  # [the live LibsumoSimulation or None, its process id]


def sumo_binary() -> str:
    """Path of the ``sumo`` executable of the ``eclipse-sumo`` wheel."""
    return os.path.join(sumo.SUMO_HOME, "bin", "sumo")


def netgenerate_binary() -> str:
    """Path of the ``netgenerate`` executable of the ``eclipse-sumo`` wheel."""
    return os.path.join(sumo.SUMO_HOME, "bin", "netgenerate")


def libsumo_in_use() -> bool:
    """Whether a live env of this process holds the libsumo slot.

    A forked child (a vector-env worker) inherits the parent's record but not its use: the
    slot counts as held only in the process that took it.
    """
    return _libsumo_owner[0] is not None and _libsumo_owner[1] == os.getpid()


class Simulation:
    """A SUMO simulation on a fixed set of lanes; subclasses bind the API module.

    :param lanes: the lanes whose counts :meth:`lane_counts` returns, in that order.
    """

    backend = ""

    def __init__(self, lanes: Sequence[str]) -> None:
        self.lanes = list(lanes)
        self.api: Any = None
        self.started = False
        self._watched: set[str] = set()  # vehicles subscribed by vehicle_waiting
        self._departures: dict[str, float] = {}  # running vehicles' departure times (running_departures)

    def load(self, options: Sequence[str]) -> None:
        """(Re)start the simulation at time 0 with ``options`` (net, routes, seed, ...)."""
        raise NotImplementedError

    def close(self) -> None:
        """End the simulation and release its slot or process."""
        raise NotImplementedError

    @property
    def time(self) -> float:
        """Simulated time, in seconds."""
        return float(self.api.simulation.getTime())

    def run_until(self, t: float) -> None:
        """Advance to simulated time ``t``."""
        self.api.simulationStep(float(t))  # a float: TraCI reads a large int as milliseconds

    def set_states(self, tls_ids: Sequence[str], states: Sequence[str]) -> None:
        """Hold signals ``tls_ids`` in the given link states until set again."""
        set_state = self.api.trafficlight.setRedYellowGreenState
        for tls, state in zip(tls_ids, states):
            set_state(tls, state)

    def add_vehicles(
        self,
        ids: Sequence[str],
        routes: Sequence[str],
        departs: Sequence[float],
        types: Sequence[str] | None = None,
    ) -> None:
        """Schedule vehicles on predefined routes (departure times may lie in the future), of
        SUMO's default vehicle type or of the given ``vType`` ids."""
        add = self.api.vehicle.add
        if types is None:
            for vid, route, depart in zip(ids, routes, departs):
                add(vid, route, depart=f"{depart:.2f}", departLane="best", departSpeed="max")
        else:
            for vid, route, depart, vtype in zip(ids, routes, departs, types):
                add(vid, route, typeID=vtype, depart=f"{depart:.2f}", departLane="best", departSpeed="max")

    def lane_mean_speeds(self) -> NDArray[np.float64]:
        """Mean speed (m/s) of the vehicles on each lane, last step; SUMO gives an empty lane's speed limit."""
        get = self.api.lane.getLastStepMeanSpeed
        return np.fromiter((get(x) for x in self.lanes), float, len(self.lanes))

    def lane_speed_limits(self) -> NDArray[np.float64]:
        """Each lane's speed limit, m/s."""
        get = self.api.lane.getMaxSpeed
        return np.fromiter((get(x) for x in self.lanes), float, len(self.lanes))

    def lane_counts(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Vehicles and halting vehicles (speed < 0.1 m/s) on each lane, last step."""
        lane = self.api.lane
        veh = np.fromiter((lane.getLastStepVehicleNumber(x) for x in self.lanes), float, len(self.lanes))
        halt = np.fromiter((lane.getLastStepHaltingNumber(x) for x in self.lanes), float, len(self.lanes))
        return veh, halt

    def vehicle_waiting(self) -> dict[str, dict[int, Any]]:
        """``{vehicle: {VAR_LANE_ID: lane, VAR_ACCUMULATED_WAITING_TIME: s}}`` of every running vehicle.

        One ``getIDList`` per call, one subscription per new vehicle, and one batched read
        of all subscription results (subscriptions end with the vehicle, and at a load).
        """
        vehicle = self.api.vehicle
        ids = vehicle.getIDList()
        if len(ids) != len(self._watched) or not self._watched.issuperset(ids):
            for v in set(ids) - self._watched:
                vehicle.subscribe(v, _VEHICLE_VARS)  # answers at once on both backends
            self._watched = set(ids)
        return vehicle.getAllSubscriptionResults()

    def vehicle_places(self) -> tuple[list[str], NDArray[np.float64], NDArray[np.float64]]:
        """``(lanes, positions, speeds)`` of every running vehicle: its lane, metres from the
        lane's start, and m/s (for drawing; a query per vehicle, made only by ``render``)."""
        vehicle = self.api.vehicle
        ids = vehicle.getIDList()
        lanes = [vehicle.getLaneID(v) for v in ids]
        where = np.fromiter((vehicle.getLanePosition(v) for v in ids), float, len(ids))
        speed = np.fromiter((vehicle.getSpeed(v) for v in ids), float, len(ids))
        return lanes, where, speed

    def signal_states(self, tls_ids: Sequence[str]) -> list[str]:
        """The link states (``G``, ``g``, ``y``, ``r``, ...) that signals ``tls_ids`` show now."""
        get = self.api.trafficlight.getRedYellowGreenState
        return [get(tls) for tls in tls_ids]

    def error_output(self) -> str:
        """What the simulator printed about its last error, if it is not in the exception."""
        return ""

    def teleports(self) -> int:
        """Teleports started since the simulation was loaded."""
        return int(float(self.api.simulation.getParameter("", "stats.teleports.total")))

    def trip_stats(self) -> dict[str, float]:
        """SUMO's tripinfo aggregates over arrived vehicles: count, mean duration and time loss, and
        the summed depart delay (insertion time - scheduled departure, s)."""
        get = self.api.simulation.getParameter
        keys = ("count", "duration", "timeLoss", "totalDepartDelay")
        return {k: float(get("", f"device.tripinfo.{k}")) for k in keys}

    def running_departures(self) -> NDArray[np.float64]:
        """Departure times of the vehicles now in the network.

        Each vehicle's departure is asked once and remembered (a vehicle's departure never
        changes), so a call costs one ``getIDList`` and a query per vehicle that departed
        since the last call, not one per vehicle in the network (hundreds of TraCI round
        trips a step on the CityFlow cities).
        """
        vehicle = self.api.vehicle
        ids = vehicle.getIDList()
        known = self._departures
        fresh = {v: vehicle.getDeparture(v) for v in ids if v not in known}
        if len(known) + len(fresh) != len(ids):  # some have arrived: forget them
            known = {v: known[v] for v in ids if v in known}
        known.update(fresh)
        self._departures = known
        return np.fromiter(known.values(), float, len(known))

    def running_ids(self) -> tuple[str, ...]:
        """The vehicles in the network at the last :meth:`running_departures` call (no TraCI query)."""
        return tuple(self._departures)

    def pending_ids(self) -> tuple[str, ...]:
        """Vehicles due to depart that SUMO could not insert yet (the insertion backlog)."""
        return tuple(self.api.simulation.getPendingVehicles())


class LibsumoSimulation(Simulation):
    """The process's single in-process libsumo simulation."""

    backend = "libsumo"

    def __init__(self, lanes: Sequence[str]) -> None:
        if libsumo_in_use():
            raise RuntimeError(
                "libsumo runs one simulation per process and another live traffic env holds it: "
                "close that env first, or build this one with backend='auto' or 'traci' "
                "(a private sumo subprocess), or run it in another process (gymnasium AsyncVectorEnv)"
            )
        super().__init__(lanes)
        self.api = libsumo
        _libsumo_owner[:] = [self, os.getpid()]

    def load(self, options: Sequence[str]) -> None:
        self._watched, self._departures = set(), {}
        if self.started:
            libsumo.load(list(options))
        else:
            libsumo.start([sumo_binary(), *options])
            self.started = True

    def lane_mean_speeds(self) -> NDArray[np.float64]:
        get, lanes = _libsumo_lane_speed, self.lanes
        return np.array([get(x) for x in lanes], float)

    def lane_counts(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        # the compiled getters directly (the Python wrappers double the cost); on libsumo,
        # direct getters beat lane subscriptions (measured: 120 us vs 430 us + 300 us of step)
        veh, halt, lanes = _libsumo_lane_vehicles, _libsumo_lane_halting, self.lanes
        return np.array([veh(x) for x in lanes], float), np.array([halt(x) for x in lanes], float)

    def close(self) -> None:
        if _libsumo_owner[0] is self and _libsumo_owner[1] == os.getpid():
            if self.started:
                with contextlib.suppress(*SUMO_ERRORS):
                    libsumo.close()
            _libsumo_owner[:] = [None, 0]
        self.started = False


class TraciSimulation(Simulation):
    """A private ``sumo`` subprocess driven over TraCI; lane counts come by subscription."""

    backend = "traci"

    def __init__(self, lanes: Sequence[str]) -> None:
        super().__init__(lanes)
        self.label = f"cmarl_traffic_{os.getpid()}_{next(_labels)}"
        self.proc: subprocess.Popen | None = None
        self.stderr: Any = None

    def load(self, options: Sequence[str]) -> None:
        self._watched, self._departures = set(), {}
        if self.started:
            self.api.load(list(options))
        else:
            port = traci.getFreeSocketPort()
            cmd = [sumo_binary(), *options, "--remote-port", str(port)]
            self.stderr = tempfile.TemporaryFile()  # sumo's error messages, for SumoError
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=self.stderr)
            try:  # traci.start would poll the port once a second; sumo is up in ~0.1 s
                with contextlib.redirect_stdout(io.StringIO()):  # traci prints every retry
                    self.api = traci.connect(
                        port, numRetries=400, proc=proc, waitBetweenRetries=0.025, label=self.label
                    )
            except BaseException as e:
                proc.kill()
                proc.wait()
                message = self.error_output() or str(e)
                self.stderr.close()
                self.stderr = None
                if isinstance(e, SUMO_ERRORS):
                    raise SumoError(f"sumo did not start: {message}") from e
                raise
            self.proc = proc
            self.started = True
        for lane in self.lanes:  # subscriptions do not survive a load
            self.api.lane.subscribe(lane, (*_LANE_VARS, traci.constants.LAST_STEP_MEAN_SPEED))

    def lane_counts(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        results = self.api.lane.getAllSubscriptionResults()
        veh = np.array([results[x][_LANE_VARS[0]] for x in self.lanes], float)
        halt = np.array([results[x][_LANE_VARS[1]] for x in self.lanes], float)
        return veh, halt

    def lane_mean_speeds(self) -> NDArray[np.float64]:
        results = self.api.lane.getAllSubscriptionResults()  # one round trip, not one per lane
        speed = traci.constants.LAST_STEP_MEAN_SPEED
        return np.array([results[x][speed] for x in self.lanes], float)

    def close(self) -> None:
        if self.started:
            try:
                self.api.close()
            except (*SUMO_ERRORS, OSError):
                pass  # the subprocess already ended
            self.started = False
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.kill()
            self.proc.wait()
            self.proc = None
        if self.stderr is not None:
            self.stderr.close()
            self.stderr = None

    def error_output(self) -> str:
        """The last lines sumo wrote to its standard error."""
        if self.stderr is None:
            return ""
        self.stderr.seek(0)
        lines = self.stderr.read().decode(errors="replace").strip().splitlines()
        return "; ".join(lines[-3:])


#: content digest of a net (+ route file, begin time) -> SUMO's complaint ("" when it loads)
_checked_inputs: dict[tuple[str, ...], str] = {}
#: (path, size, mtime) -> content digest, so that an unchanged file is not read again
_file_digests: dict[tuple[str, int, int], str] = {}


def _digest(path: str) -> str:
    stat = os.stat(path)
    key = (os.path.abspath(path), stat.st_size, stat.st_mtime_ns)
    if key not in _file_digests:
        digest = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
        _file_digests[key] = digest.hexdigest()
    return _file_digests[key]


def _sumo_complaint(options: Sequence[str], begin: int) -> str:
    """What a ``sumo`` subprocess says about loading ``options`` for one simulated second ("" if it loads)."""
    quiet = ("--no-step-log", "true", "--duration-log.disable", "true", "--no-warnings", "true")
    cmd = [sumo_binary(), *options, "--begin", str(begin), "--end", str(begin + 1), *quiet]
    done = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, timeout=600)
    if done.returncode == 0:
        return ""
    lines = [x for x in done.stderr.decode(errors="replace").splitlines() if x.startswith("Error")]
    how = f"sumo exited with {done.returncode}" if done.returncode > 0 else f"sumo died of signal {-done.returncode}"
    return "; ".join([*dict.fromkeys(lines)][:3] + [how])


#: the route-file elements that put something on the road, and those that spread them over time
_DEPARTING = ("vehicle", "trip", "person", "container")
_FLOWS = ("flow", "personFlow", "containerFlow")
#: (route file digest, begin) -> why nothing departs ("" when something can)
_checked_departures: dict[tuple[str, int], str] = {}


def _seconds(text: str | None) -> float | None:
    """A SUMO time attribute (``"25200"``, ``"7:00:00"``, ``"1:07:00:00"``) in seconds; None if not a time."""
    if text is None:
        return None
    try:
        parts = [float(x) for x in text.split(":")]
    except ValueError:
        return None
    if not 1 <= len(parts) <= 4 or any(x != x for x in parts):
        return None
    return sum(x * unit for x, unit in zip(reversed(parts), (1, 60, 3600, 86400)))


def _can_depart(tag: str, attrib: dict[str, str], interval: dict[str, str], begin: int) -> bool:
    """Whether the element might put a vehicle (or person, container) on the road at or after ``begin``.

    Anything not plainly in the past counts: ``depart="triggered"`` and the other special
    departures, a flow without an end, times this reader does not understand (SUMO has
    already accepted the file, so such a value means something to it).
    """
    if tag in _DEPARTING:
        t = _seconds(attrib.get("depart"))
        return t is None or t >= begin
    if attrib.get("number", "").strip() == "0":
        return False
    end = attrib.get("end", interval.get("end"))
    t = _seconds(end)
    return end is None or t is None or t > begin


def _departure_complaint(route_file: str, begin: int) -> str:
    """Why no vehicle of ``route_file`` can depart at or after ``begin`` s; "" if one can (or the file is not XML)."""
    with open(route_file, "rb") as f:
        opener = gzip.open if f.read(2) == b"\x1f\x8b" else open
    counts: dict[str, int] = {}
    latest = -math.inf
    root = ""
    intervals: list[dict[str, str]] = [{}]
    try:
        with opener(route_file, "rb") as f:
            for event, element in ET.iterparse(f, events=("start", "end")):
                tag = element.tag
                if event == "end":
                    if tag == "interval":
                        intervals.pop()
                    element.clear()
                    continue
                root = root or tag
                if tag == "include":
                    return ""  # another file's demand: SUMO's to judge
                if tag == "interval":
                    intervals.append(dict(element.attrib))
                if tag in _DEPARTING or tag in _FLOWS:
                    if _can_depart(tag, element.attrib, intervals[-1], begin):
                        return ""
                    counts[tag] = counts.get(tag, 0) + 1
                    last = element.get("depart") if tag in _DEPARTING else element.get("end", intervals[-1].get("end"))
                    t = _seconds(last)
                    latest = latest if t is None else max(latest, t)
                elif tag != root:
                    counts.setdefault(f"<{tag}>", 0)
                    counts[f"<{tag}>"] += 1
    except ET.ParseError:
        return ""  # SUMO's own check says what is wrong with it
    kinds = ("vehicle", "trip", "flow", "person", "personFlow", "container", "containerFlow")
    if not any(counts.get(k) for k in kinds):
        held = ", ".join(f"{n} {k}" for k, n in list(counts.items())[:5]) or "nothing"
        held += ", ..." if len(counts) > 5 else ""
        hint = " (a net file?)" if root == "net" else ""
        return (
            f"it defines no vehicle, trip, flow, person or container (expected <routes> holding some; "
            f"found <{root}>{hint} holding {held})"
        )
    found = ", ".join(f"{counts[k]} {k}(s)" for k in kinds if counts.get(k))
    return (
        f"none of its {found} can depart at or after begin_time={begin} s: the last one departs "
        f"(or ends) at {latest:g} s; expected a begin_time before that"
    )


def check_departures(route_file: str, begin: int = 0) -> None:
    """Make sure something in ``route_file`` can depart at or after ``begin`` s.

    SUMO accepts a route file in which nothing can ever depart (a file of unknown elements,
    the net file given as the route file, departures all before ``--begin``) and runs an
    empty network; an env would then learn on zero vehicles. The verdict is cached per file
    content and begin time. A file that is not XML passes: SUMO's own check names its fault.

    :raises SumoError: naming the file, what it holds and the begin time.
    """
    key = (_digest(route_file), int(begin))
    if key not in _checked_departures:
        _checked_departures[key] = _departure_complaint(route_file, int(begin))
    if _checked_departures[key]:
        raise SumoError(f"no vehicle can depart from the route file {route_file!r}: {_checked_departures[key]}")


def check_inputs(net_file: str, route_file: str | None, begin: int = 0, departures: bool = False) -> None:
    """Make sure SUMO can load ``net_file`` (and ``route_file``) before a simulation starts.

    libsumo has no way back from some bad files (a net with corrupt shapes kills the process
    inside ``libsumo.start``), so the files are first loaded by a ``sumo`` subprocess for one
    simulated second: the net alone, then with the routes, so that the error names the bad
    file. The verdict is cached per file content, so repeated resets pay nothing.

    :param departures: also refuse a route file in which nothing can depart at or after
        ``begin`` (:func:`check_departures`), checked after the net and before SUMO loads
        the routes (SUMO catches up to a late ``--begin`` ``--route-steps`` at a time, which
        takes hours for ``begin=10**12``). Not for a task that adds its vehicles itself (a
        route file of route and type definitions only).
    :raises SumoError: naming the file and SUMO's own message (or what the file lacks).
    """
    files = [("net file", net_file, ["-n", net_file])]
    if route_file is not None:
        files.append(("route file", route_file, ["-n", net_file, "-r", route_file]))
    key: tuple[str, ...] = (str(begin),)
    for what, path, options in files:
        if what == "route file" and departures:
            check_departures(path, begin)
        key += (_digest(path),)
        if key not in _checked_inputs:
            _checked_inputs[key] = _sumo_complaint(options, begin)
        if _checked_inputs[key]:
            raise SumoError(f"SUMO cannot load the {what} {path!r}: {_checked_inputs[key]}")


def open_simulation(backend: str, lanes: Sequence[str]) -> Simulation:
    """A new simulation on ``backend`` (see the module docstring for the rules)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r}: expected one of {BACKENDS}")
    if backend == "libsumo" or (backend == "auto" and not libsumo_in_use()):
        return LibsumoSimulation(lanes)
    return TraciSimulation(lanes)


def release_on_collect(owner: object, sim: Simulation) -> weakref.finalize:
    """Close ``sim`` when ``owner`` is garbage-collected (an env dropped without ``close``)."""
    return weakref.finalize(owner, sim.close)
