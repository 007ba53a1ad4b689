"""Reference controllers on the traffic presets: fixed-time, max-pressure and random.

Each controller (:mod:`cmarl_envs.traffic.baselines`) runs full episodes (3,600 simulated
seconds, 720 decisions of 5 s) of ``traffic_grid3x4`` and ``traffic_grid4x4`` with
contexts drawn from the default ``"train"`` distribution, ``reset(seed=s)`` for each seed
(the same contexts for every controller), and the table gives the mean +- standard
deviation over seeds of the episode metrics (``docs/traffic.md``, Metrics): mean queue
(halting vehicles, network total), mean delay (SUMO timeLoss of finished trips, s), mean
travel time (finished trips, s), and vehicles left in the network at the end.

    python benchmarks/traffic_baselines.py            # 5 seeds
    python benchmarks/traffic_baselines.py --seeds 2 --presets traffic_grid3x4
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from datetime import datetime, timezone

import numpy as np

import cmarl_envs
from cmarl_envs.traffic.baselines import FixedTimeController, MaxPressureController, RandomController

CONTROLLERS = {
    "fixed-time (30 s)": lambda env, seed: FixedTimeController(env, green_time=30),
    "max-pressure": lambda env, seed: MaxPressureController(env),
    "random": lambda env, seed: RandomController(env, seed=seed),
}
METRICS = (
    ("mean_queue", "mean queue (veh)", 1),
    ("mean_delay", "mean delay (s)", 1),
    ("mean_travel_time", "mean travel time (s)", 1),
    ("vehicles_in_network", "vehicles left", 0),
)


def episode(preset: str, controller: str, seed: int) -> dict[str, float]:
    """The metrics of one full episode of ``preset`` under ``controller``."""
    env = cmarl_envs.make(preset)
    ctrl = CONTROLLERS[controller](env, seed)
    obs, infos = env.reset(seed=seed)
    while env.agents:
        obs, _, _, _, infos = env.step(ctrl(obs, infos))
    out = env.metrics()
    env.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--presets", nargs="+", default=["traffic_grid3x4", "traffic_grid4x4"])
    args = parser.parse_args()
    start = time.perf_counter()
    rows = []
    for preset in args.presets:
        for name in CONTROLLERS:
            runs = [episode(preset, name, s) for s in range(args.seeds)]
            cells = []
            for key, _, digits in METRICS:
                v = np.array([r[key] for r in runs], float)
                cells.append(f"{v.mean():.{digits}f} ± {v.std():.{digits}f}")
            rows.append(f"| `{preset}` | {name} | " + " | ".join(cells) + " |")
            print(rows[-1], flush=True)
    wall = time.perf_counter() - start
    date = datetime.now(timezone.utc).strftime("%Y-%m-%d")
    print()
    print(
        f"{args.seeds} seeds (0..{args.seeds - 1}) per cell, mean ± std over seeds; 3,600-s episodes, "
        f"train contexts. `python benchmarks/traffic_baselines.py`, {date}, "
        f"{platform.processor() or platform.machine()} ({os.cpu_count()} cores), {wall:.0f} s wall."
    )
    print()
    print("| preset | controller | " + " | ".join(label for _, label, _ in METRICS) + " |")
    print("|---|---|" + "---|" * len(METRICS))
    print("\n".join(rows))


if __name__ == "__main__":
    main()
