"""CPU and wall time of a traffic vector env: SUMOs behind TraCI in one process, or one libsumo per worker.

libsumo runs one simulation per process. So a vector env of ``N`` traffic envs in one process
(``SyncVectorEnv``, what ``CAID(factory, n_envs=N)`` and the study's runs use) gives the first env
libsumo and the other ``N - 1`` a ``sumo`` subprocess each, spoken to over TraCI's socket;
``AsyncVectorEnv`` gives every env a worker process of its own, each with libsumo. Which costs
less CPU is what matters on a machine whose cores are all busy with runs; which is faster in wall
time is what matters on an idle one. Both step the same seeded episodes with the same random
allowed actions, and the script checks that they give the same rewards (libsumo and TraCI
simulate alike).

CPU time is summed over the whole process tree (this process, its workers and every ``sumo``
beneath them) from ``/proc/<pid>/stat`` just before and after the timed steps, so the SUMO
subprocesses and the workers count.

    python benchmarks/traffic_vector_modes.py                      # Jinan, 8 envs, 300 steps, continuing
    python benchmarks/traffic_vector_modes.py --no-continuing      # SUMO restarted at every episode
    python benchmarks/traffic_vector_modes.py --task traffic_hangzhou_4x4 --envs 4 --steps 100
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import gymnasium
import numpy as np
from physics_throughput import cpu_seconds

import cmarl_envs
from cmarl_envs.wrappers import JointAgentEnv


def tree_pids(root: int) -> list[int]:
    """``root`` and all its live descendants."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # gone meanwhile
            continue
        children.setdefault(int(fields[1]), []).append(int(entry.name))
    out, todo = [], [root]
    while todo:
        pid = todo.pop()
        out.append(pid)
        todo.extend(children.get(pid, []))
    return out


def tree_cpu_seconds(root: int) -> float:
    """User plus system CPU seconds of ``root``'s live process tree."""
    return sum(cpu_seconds(pid) or 0.0 for pid in tree_pids(root))  # a process gone meanwhile counts 0


def factory(task: str, max_cycles: int, continuing: bool):
    return lambda: JointAgentEnv(cmarl_envs.make(task, max_cycles=max_cycles, continuing=continuing))


def legal_random(masks: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One uniformly random allowed action per agent: ``masks`` is ``[N, n, A]``."""
    scores = rng.random(masks.shape) * masks
    return scores.argmax(-1)


def measure(mode: str, args: argparse.Namespace) -> dict[str, float]:
    fns = [factory(args.task, args.max_cycles, args.continuing) for _ in range(args.envs)]
    venv = gymnasium.vector.SyncVectorEnv(fns) if mode == "sync" else gymnasium.vector.AsyncVectorEnv(fns)
    try:
        obs, _ = venv.reset(seed=args.seed)
        rng = np.random.default_rng(args.seed)
        for _ in range(args.warmup):
            obs, *_ = venv.step(legal_random(obs["action_mask"], rng))
        cpu0, wall0 = tree_cpu_seconds(os.getpid()), time.perf_counter()
        reward = 0.0
        for _ in range(args.steps):
            obs, r, *_ = venv.step(legal_random(obs["action_mask"], rng))
            reward += float(np.sum(r))
        wall, cpu = time.perf_counter() - wall0, tree_cpu_seconds(os.getpid()) - cpu0
    finally:
        venv.close()
    return {"cpu_ms": 1e3 * cpu / args.steps, "wall_ms": 1e3 * wall / args.steps, "reward": reward}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="traffic_jinan_3x4")
    parser.add_argument("--envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=300, help="timed vector steps")
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--max-cycles", type=int, default=72, help="decisions per episode (PyTSC's Table 1 episodes)")
    parser.add_argument(
        "--continuing",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="episodes as slices of one continuing hour (the Table 1 runs'); --no-continuing: a new SUMO each episode",
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rows = {mode: measure(mode, args) for mode in ("sync", "async")}
    load = " ".join(Path("/proc/loadavg").read_text().split()[:3])
    episodes = "continuing" if args.continuing else "restarting"
    print(
        f"{args.task}, {args.envs} envs, {episodes} episodes of {args.max_cycles} decisions, {args.steps} vector steps "
        f"after {args.warmup}; load average {load}"
    )
    print("| mode | processes | CPU ms per vector step | wall ms per vector step | reward sum |")
    print("|---|---|---|---|---|")
    layout = {"sync": "1 libsumo + TraCI to N-1 sumo", "async": "N workers, libsumo each"}
    for mode, r in rows.items():
        print(f"| {mode} | {layout[mode]} | {r['cpu_ms']:.1f} | {r['wall_ms']:.1f} | {r['reward']:.6f} |")
    same = rows["sync"]["reward"] == rows["async"]["reward"]
    print(f"same rewards in both modes: {same}; async/sync CPU {rows['async']['cpu_ms'] / rows['sync']['cpu_ms']:.2f}x")


if __name__ == "__main__":
    main()
