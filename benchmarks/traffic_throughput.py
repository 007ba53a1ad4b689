"""Simulated seconds per wall-clock second: raw SUMO, sumo-rl and ours on the same scenario.

The scenario is sumo-rl's ``4x4-Lucas`` network with its ``4x4c1c2c1c2`` routes (16
signals; the files ship inside the ``sumo-rl`` package, ``pip install sumo-rl==1.4.5``, in
the ``bench`` extra). Every contender runs one episode of ``--sim-seconds`` simulated
seconds on libsumo, in a fresh process of its own (libsumo holds one simulation per
process), reset and SUMO's start included:

- ``raw SUMO``: ``simulationStep`` second by second, the network's own signal programs
  (for scale: no control, no observations);
- ``sumo-rl``: its ``SumoEnvironment`` (multi-agent, ``LIBSUMO_AS_TRACI=1``, default
  observation and reward), a uniformly random action per signal every decision;
- ``ours``: ``cmarl_envs.make("traffic_net", net_file=..., route_file=...)``, a uniformly
  random action among those its mask allows, every decision.

Both controllers decide every ``--delta-time`` seconds with 3 s of yellow and a 5 s
minimum green. For each controller the share of wall time spent outside SUMO's own
``simulationStep`` is reported too (its overhead: observations, rewards, signal changes,
Python). Contenders alternate over ``--repeats`` rounds, round ``r`` with seed
``--seed + r`` for everyone; the table gives the medians. The random policies jam the
network (no teleports), so SUMO's own work varies from seed to seed: the last columns give
the vehicles in the network and waiting to enter at the end, to compare like with like.

The issue's bar: ours at least 1.5 times sumo-rl, and our overhead at most 20 %.

    python benchmarks/traffic_throughput.py
    python benchmarks/traffic_throughput.py --sim-seconds 1800 --repeats 5
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

CONTENDERS = ("raw", "sumo-rl", "ours")
LABELS = {"raw": "raw SUMO (own programs)", "sumo-rl": "sumo-rl SumoEnvironment", "ours": "ours (traffic_net)"}


def lucas_files() -> tuple[str, str]:
    """sumo-rl's 4x4-Lucas net and its 4x4c1c2c1c2 routes, from the installed package."""
    spec = importlib.util.find_spec("sumo_rl")
    if spec is None or spec.origin is None:
        raise SystemExit("sumo-rl is not installed: pip install sumo-rl==1.4.5 (or the project's bench extra)")
    nets = Path(spec.origin).parent / "nets" / "4x4-Lucas"
    return str(nets / "4x4.net.xml"), str(nets / "4x4c1c2c1c2.rou.xml")


class StepTimer:
    """Wraps ``libsumo.simulationStep`` to add up the wall time SUMO itself spends simulating.

    Also where ``traci`` re-exports libsumo's function (``LIBSUMO_AS_TRACI``): create it after
    importing the contender.
    """

    def __init__(self) -> None:
        import libsumo

        self.total = 0.0
        inner = libsumo.simulationStep

        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                self.total += time.perf_counter() - t

        libsumo.simulationStep = timed
        traci = sys.modules.get("traci")
        if traci is not None and getattr(traci, "simulationStep", None) is inner:
            traci.simulationStep = timed


def traffic_at_end() -> dict[str, float]:
    """Vehicles in the network and vehicles still waiting to enter it, from the live libsumo simulation."""
    import libsumo

    return {"running": libsumo.vehicle.getIDCount(), "waiting": len(libsumo.simulation.getPendingVehicles())}


def run_raw(net: str, routes: str, seconds: int, seed: int) -> dict[str, float]:
    import libsumo
    import sumo

    timer = StepTimer()
    start = time.perf_counter()
    libsumo.start([
        os.path.join(sumo.SUMO_HOME, "bin", "sumo"), "-n", net, "-r", routes, "--seed", str(seed),
        "--no-step-log", "true", "--no-warnings", "true", "--time-to-teleport", "-1",
    ])  # fmt: skip
    for t in range(1, seconds + 1):
        libsumo.simulationStep(float(t))
    end = traffic_at_end()
    libsumo.close()
    return {"wall": time.perf_counter() - start, "in_sumo": timer.total, **end}


def run_sumo_rl(net: str, routes: str, seconds: int, seed: int, delta_time: int) -> dict[str, float]:
    import numpy as np
    import sumo

    os.environ["LIBSUMO_AS_TRACI"] = "1"
    os.environ.setdefault("SUMO_HOME", sumo.SUMO_HOME)  # sumo-rl refuses to import without it
    from sumo_rl import SumoEnvironment

    timer = StepTimer()
    rng = np.random.default_rng(seed)
    start = time.perf_counter()
    env = SumoEnvironment(
        net_file=net, route_file=routes, num_seconds=seconds, delta_time=delta_time, yellow_time=3, min_green=5,
        single_agent=False, sumo_seed=seed, sumo_warnings=False, use_gui=False,
    )  # fmt: skip
    env.reset()
    done = {"__all__": False}
    while not done["__all__"]:
        actions = {ts: int(rng.integers(env.action_spaces(ts).n)) for ts in env.ts_ids}
        _, _, done, _ = env.step(actions)
    end = traffic_at_end()
    env.close()
    return {"wall": time.perf_counter() - start, "in_sumo": timer.total, **end}


def run_ours(net: str, routes: str, seconds: int, seed: int, delta_time: int) -> dict[str, float]:
    import numpy as np

    import cmarl_envs

    timer = StepTimer()
    rng = np.random.default_rng(seed)
    start = time.perf_counter()
    env = cmarl_envs.make(
        "traffic_net", net_file=net, route_file=routes, max_cycles=seconds // delta_time, delta_time=delta_time,
        yellow_time=3, min_green=5, backend="libsumo",
    )  # fmt: skip
    _, infos = env.reset(seed=seed)
    while env.agents:
        actions = {}
        for a in env.agents:
            allowed = np.flatnonzero(infos[a]["action_mask"])
            actions[a] = int(allowed[rng.integers(len(allowed))])
        _, _, _, _, infos = env.step(actions)
    end = traffic_at_end()
    env.close()
    return {"wall": time.perf_counter() - start, "in_sumo": timer.total, **end}


def child(args: argparse.Namespace) -> None:
    net, routes = lucas_files()
    if args.child == "raw":
        out = run_raw(net, routes, args.sim_seconds, args.seed)
    elif args.child == "sumo-rl":
        out = run_sumo_rl(net, routes, args.sim_seconds, args.seed, args.delta_time)
    else:
        out = run_ours(net, routes, args.sim_seconds, args.seed, args.delta_time)
    print(json.dumps(out))


def measure(name: str, args: argparse.Namespace, seed: int) -> dict[str, float]:
    cmd = [sys.executable, __file__, "--child", name, "--sim-seconds", str(args.sim_seconds), "--seed", str(seed),
           "--delta-time", str(args.delta_time)]  # fmt: skip
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sim-seconds", type=int, default=3600, help="simulated seconds per episode")
    parser.add_argument("--delta-time", type=int, default=5, help="seconds between decisions")
    parser.add_argument("--repeats", type=int, default=3, help="rounds; the median is reported")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--child", choices=CONTENDERS, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args)
        return
    lucas_files()  # fail early when sumo-rl is missing
    runs: dict[str, list[dict[str, float]]] = {c: [] for c in CONTENDERS}
    for r in range(args.repeats):  # round r: every contender on seed + r (SUMO's seed and the random actions)
        for c in CONTENDERS:
            runs[c].append(measure(c, args, args.seed + r))
    print(f"# {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.processor() or platform.machine()}, "
          f"load {os.getloadavg()[0]:.2f}; 4x4-Lucas / 4x4c1c2c1c2, {args.sim_seconds} s episodes, "
          f"delta_time {args.delta_time}, median of {args.repeats}")  # fmt: skip
    print("| contender | simulated s per wall s | wall s per episode | outside simulationStep "
          "| vehicles in the net at the end | waiting to enter |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    rate = {}
    for c in CONTENDERS:
        walls = [r["wall"] for r in runs[c]]
        shares = [1 - r["in_sumo"] / r["wall"] for r in runs[c]]
        rate[c] = args.sim_seconds / statistics.median(walls)
        share = "" if c == "raw" else f"{100 * statistics.median(shares):.1f} %"
        running = statistics.median(r["running"] for r in runs[c])
        waiting = statistics.median(r["waiting"] for r in runs[c])
        wall = statistics.median(walls)
        print(f"| {LABELS[c]} | {rate[c]:,.0f} | {wall:.2f} | {share} | {running:.0f} | {waiting:.0f} |")
    print(f"ours / sumo-rl: {rate['ours'] / rate['sumo-rl']:.2f}x (bar: >= 1.5); ours / raw SUMO: "
          f"{rate['ours'] / rate['raw']:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
