"""Env-steps per second of the physics tasks, beside VMAS on the CPU in the same run.

For each physics task and batch size B, B episodes are stepped in one process through
``gymnasium.make_vec("cmarl_envs/<Name>-v0", num_envs=B)`` (the native
:class:`~cmarl_envs.core.vector.BatchedJointVectorEnv`) with random discrete actions drawn
ahead of time. When ``vmas`` is importable, VMAS runs the same scenario with the same
scenario kwargs, batch size and action type (``Discrete(9)``) on the CPU, with
``torch.set_num_threads(1)`` unless ``--vmas-threads`` says otherwise. The PettingZoo
``ParallelEnv`` (dict API, one episode) is timed too, as an extra column.

``--workers 1 2`` also times ours sharded over W worker processes
(``make_vec(..., num_workers=W)``, :mod:`cmarl_envs.core.sharded_vector`); VMAS then runs
with each of the same numbers of torch threads (unless ``--vmas-threads`` lists others),
and the table gets one column per W and thread count, ours/VMAS at equal counts, and the
scaling from the fewest to the most workers (threads).

Workload, timed after ``reset`` and a short warm-up: env-steps = B * steps. Ours resets
finished episodes itself (autoreset, at each task's default ``max_cycles``); VMAS is
stepped as it comes (``max_steps=None``, its default infinite horizon), so it never pays
for a reset. Each rate is the best of ``--repeats`` measurements, ours and VMAS taken in
turn, since a shared machine's load comes and goes.

The project's bars: at B = 8 at least 10x VMAS's CPU rate on every task, and at B = 64 not
slower than VMAS; at B >= 1024 (issues 17 and 27) not slower than VMAS with as many threads
as we have workers.

Every run also prints microseconds per env-step against B for each column (the inverse of
the rates). ``--parts STEPS`` times STEPS more steps of ours (one process) per task and B
and splits an env-step's time: numpy work on the physics records, the C calls that write
velocities and step the spaces (and, timed apart afterwards, the writes alone; the rest
of those calls is Chipmunk's stepping), reading the state back, the position clamp,
resets (the task's ``reset_envs``, with
the physics engine's restore of each space) and the rest (the task's rewards and
observations, the engine's actions, contexts and infos: Python and numpy). ``--memory``
measures bytes per env at the largest B, ours and VMAS, each in a fresh process (resident
memory after building the env and 20 steps, less before, over B).

Usage::

    python benchmarks/physics_throughput.py                      # every task, B = 1, 8, 64
    python benchmarks/physics_throughput.py --tasks balance --seconds 5 --markdown
    python benchmarks/physics_throughput.py --batch-sizes 1024 4096 --workers 1 2 --no-pettingzoo
    python benchmarks/physics_throughput.py --batch-sizes 8 64 256 1024 4096 --steps 100 --repeats 1 \
        --workers 1 2 --no-pettingzoo --parts 100 --memory --markdown   # issue 27's table
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from importlib import metadata

import gymnasium
import numpy as np

import cmarl_envs
from cmarl_envs.core.registry import gym_id

#: our task -> (VMAS scenario, the scenario kwargs that match our defaults; BenchMARL's).
VMAS_SCENARIOS: dict[str, tuple[str, dict[str, object]]] = {
    "balance": ("balance", {"n_agents": 4}),
    "dispersion": ("dispersion", {"n_agents": 4, "n_food": 4, "share_reward": True, "food_radius": 0.02}),
    "passage": ("passage", {"shared_reward": True}),
    "reverse_transport": ("reverse_transport", {}),
    "wheel": ("wheel", {"line_length": 1}),
}
BAR_AT_8 = 10.0  # ours / VMAS at B = 8
BAR_AT_64 = 1.0  # ours / VMAS at B = 64
BIG_BATCH = 1024  # from here on, the bar is ours with W workers against VMAS with W threads
BAR_BIG = 1.0
POOL = 256  # pre-drawn action batches, cycled through
WARMUP_STEPS = 10


@dataclass
class Budget:
    """A fixed number of timed steps, or (when ``steps`` is ``None``) a minimum duration, per repeat."""

    steps: int | None
    seconds: float
    repeats: int = 1
    #: with ``steps``, stop a measurement after this many seconds even if its steps are not done.
    cap: float = float("inf")


@dataclass
class Row:
    """One measurement: rates in env-steps per second, ours by number of workers and VMAS by
    number of torch threads (absent: not measured)."""

    task: str
    batch: int
    ours_by: dict[int, float] = field(default_factory=dict)
    vmas_by: dict[int, float] = field(default_factory=dict)
    pettingzoo: float | None = None
    agents: str = ""
    status: str = ""

    def ratio_at(self, count: int) -> float | None:
        """Ours with ``count`` workers over VMAS with ``count`` threads."""
        ours, vmas = self.ours_by.get(count), self.vmas_by.get(count)
        return None if ours is None or not vmas else ours / vmas

    @property
    def ratio(self) -> float | None:
        """Ours over VMAS at the largest count both have (else the largest of each)."""
        common = set(self.ours_by) & set(self.vmas_by)
        if common:
            return self.ratio_at(max(common))
        if not self.ours_by or not self.vmas_by:
            return None
        return self.ours_by[max(self.ours_by)] / self.vmas_by[max(self.vmas_by)]


def loop_rate(step: Callable[[int], object], budget: Budget) -> float:
    """Loop iterations per second of ``step(t)``, after ``WARMUP_STEPS`` untimed ones."""
    for t in range(WARMUP_STEPS):
        step(t)
    start = time.perf_counter()
    done = 0
    if budget.steps is not None:
        for done in range(1, budget.steps + 1):
            step(done)
            if time.perf_counter() - start > budget.cap:
                break
    else:
        while time.perf_counter() - start < budget.seconds:
            done += 1
            step(done)
    return done / (time.perf_counter() - start)


# ----------------------------------------------------------------------------- the three envs
def ours_rate(task: str, batch: int, budget: Budget, seed: int, workers: int = 1) -> tuple[float, int]:
    """Env-steps/s of the native vector env (sharded over ``workers`` processes when > 1), and its number of agents."""
    env = gymnasium.make_vec(gym_id(task), num_envs=batch, num_workers=workers)
    env.reset(seed=seed)
    nvec = env.single_action_space.nvec  # MultiDiscrete([A] * n)
    pool = np.random.default_rng(seed).integers(0, nvec, size=(POOL, batch, len(nvec)))
    rate = loop_rate(lambda t: env.step(pool[t % POOL]), budget)
    env.close()
    return batch * rate, len(nvec)


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` so far (Linux ``/proc``; None elsewhere)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def breakdown(task: str, batch: int, workers: int, steps: int, seed: int) -> list[str]:
    """Where a step's time goes: wall ms, this process's CPU ms and each worker's CPU ms per step.

    With one worker the whole step runs here, so its CPU time is the physics and bookkeeping;
    with W workers this process only checks actions, copies arrays out of shared memory and
    waits, and the wall time minus the slowest worker's CPU time is what waiting on the pipes
    (and on a busy machine, on the scheduler) costs.
    """
    env = gymnasium.make_vec(gym_id(task), num_envs=batch, num_workers=workers)
    env.reset(seed=seed)
    nvec = env.single_action_space.nvec
    pool = np.random.default_rng(seed).integers(0, nvec, size=(POOL, batch, len(nvec)))
    for t in range(WARMUP_STEPS):
        env.step(pool[t % POOL])
    pids = [p.pid for p in getattr(env, "processes", ())]
    before = [cpu_seconds(pid) for pid in pids]
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for t in range(steps):
        env.step(pool[t % POOL])
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    after = [cpu_seconds(pid) for pid in pids]
    env.close()
    per_worker = ["" if a is None or b is None else f"{(a - b) / steps * 1e3:.2f}" for a, b in zip(after, before)]
    return [
        task,
        str(batch),
        str(workers),
        f"{wall / steps * 1e3:.2f}",
        f"{cpu / steps * 1e3:.2f}",
        " / ".join(per_worker),
    ]


def pettingzoo_rate(task: str, budget: Budget, seed: int) -> float:
    """Env-steps/s of the PettingZoo ParallelEnv (dict actions), resetting at episode ends."""
    env = cmarl_envs.make(task)
    env.reset(seed=seed)
    names = env.possible_agents
    n_actions = env.action_space(names[0]).n
    draws = np.random.default_rng(seed).integers(0, n_actions, size=(POOL, len(names)))
    pool = [{a: int(x[i]) for i, a in enumerate(names)} for x in draws]

    def step(t: int) -> None:
        if not env.agents:
            env.reset()
        env.step(pool[t % POOL])

    rate = loop_rate(step, budget)
    env.close()
    return rate


def vmas_rate(task: str, batch: int, budget: Budget, seed: int) -> tuple[float, int]:
    """Env-steps/s of VMAS on the CPU for the same scenario, and its number of agents."""
    import torch
    import vmas

    scenario, kwargs = VMAS_SCENARIOS[task]
    env = vmas.make_env(scenario, num_envs=batch, device="cpu", continuous_actions=False, seed=seed, **kwargs)
    env.reset()
    gen = torch.Generator().manual_seed(seed)
    sizes = [env.get_agent_action_space(a).n for a in env.agents]
    pool = [[torch.randint(0, n, (batch,), generator=gen) for n in sizes] for _ in range(POOL)]
    rate = loop_rate(lambda t: env.step(pool[t % POOL]), budget)
    return batch * rate, len(sizes)


# ----------------------------------------------------------------------------- where the time goes
PARTS = ["records", "C calls", "of which writes", "read", "clamp", "resets", "rest", "total"]


def parts(task: str, batch: int, steps: int, seed: int) -> list[str]:
    """Microseconds per env-step in each part of ours (one process), over ``steps`` steps."""
    env = gymnasium.make_vec(gym_id(task), num_envs=batch)
    env.reset(seed=seed)
    nvec = env.single_action_space.nvec
    pool = np.random.default_rng(seed).integers(0, nvec, size=(POOL, batch, len(nvec)))
    for t in range(WARMUP_STEPS):
        env.step(pool[t % POOL])
    the_task = env.unwrapped.task
    world = the_task.world
    world.timings = {}
    spent = {"resets": 0.0}
    reset_envs = the_task.reset_envs

    def timed_reset(*args: object, **kwargs: object) -> None:
        start = time.perf_counter()
        reset_envs(*args, **kwargs)
        spent["resets"] += time.perf_counter() - start

    the_task.reset_envs = timed_reset
    start = time.perf_counter()
    for t in range(steps):
        env.step(pool[t % POOL])
    total = time.perf_counter() - start
    the_task.reset_envs = reset_envs
    writes = writes_alone(world, steps)
    env.close()
    per = 1e6 / (steps * batch)
    got = {**world.timings, "of which writes": writes, "resets": spent["resets"], "total": total}
    got["rest"] = total - sum(world.timings.values()) - spent["resets"]
    return [task, str(batch)] + [f"{got.get(k, 0.0) * per:.2f}" for k in PARTS]


def writes_alone(world: object, steps: int) -> float:
    """Seconds that the velocity and force writes of ``steps`` control steps take on ``world``'s spaces.

    Timed after the run, on the records of its last step (the world is discarded): the writes
    alone, without the steps between them, so "C calls" less this is the stepping.
    """
    from cmarl_envs.physics._space_io import C

    if C is None or not hasattr(world, "_ptrs"):
        return float("nan")
    each, setter = C[1].cpSpaceEachBody, world._setter
    start = time.perf_counter()
    for _ in range(steps):
        world._vel_io.rewind()
        for ptr in world._ptrs:
            each(ptr, setter, world._vel_io.data)
        for _ in range(world.substeps - 1):
            world._force_io.rewind()
            for ptr in world._ptrs:
                each(ptr, setter, world._force_io.data)
    return time.perf_counter() - start


def resident_bytes() -> int:
    """This process's resident memory (Linux ``/proc``; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        return 0


def memory_probe(which: str, task: str, batch: int, seed: int) -> float:
    """Bytes per env of ``which`` ("ours" or "vmas"): resident memory after building and 20 steps, less before."""
    if which == "vmas":
        import torch
        import vmas

        torch.set_num_threads(1)
        scenario, kwargs = VMAS_SCENARIOS[task]
        before = resident_bytes()
        env = vmas.make_env(scenario, num_envs=batch, device="cpu", continuous_actions=False, seed=seed, **kwargs)
        env.reset()
        sizes = [env.get_agent_action_space(a).n for a in env.agents]
        for _ in range(20):
            env.step([torch.randint(0, n, (batch,)) for n in sizes])
        return (resident_bytes() - before) / batch
    before = resident_bytes()
    env = gymnasium.make_vec(gym_id(task), num_envs=batch)
    env.reset(seed=seed)
    nvec = env.single_action_space.nvec
    rng = np.random.default_rng(seed)
    for _ in range(20):
        env.step(rng.integers(0, nvec, size=(batch, len(nvec))))
    return (resident_bytes() - before) / batch


def memory_row(task: str, batch: int, seed: int, with_vmas: bool) -> list[str]:
    """Bytes per env of ours and VMAS, each measured in a fresh Python process."""
    import subprocess

    out = []
    for which in ("ours", "vmas") if with_vmas and task in VMAS_SCENARIOS else ("ours",):
        code = (
            "import sys; sys.path.insert(0, 'benchmarks'); import physics_throughput as p; "
            f"print(p.memory_probe({which!r}, {task!r}, {batch}, {seed}))"
        )
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        out.append(f"{float(done.stdout.strip().splitlines()[-1]):,.0f}")
    return [task, str(batch), *out, *([""] * (2 - len(out)))]


# ----------------------------------------------------------------------------- running
def vmas_available() -> bool:
    try:
        import vmas  # noqa: F401
    except ImportError:
        return False
    return True


def measure(
    task: str,
    batch_sizes: list[int],
    budget: Budget,
    seed: int,
    with_vmas: bool,
    with_pz: bool,
    workers: list[int] = [1],  # noqa: B006 (never mutated)
    vmas_threads: list[int] = [1],  # noqa: B006
) -> list[Row]:
    """Every row of one task (one per batch size); each rate is the best of ``budget.repeats``.

    Ours and VMAS alternate within each repeat (ours with W workers, then VMAS with the
    W-th thread count), so a load spike on a shared machine hits both rather than one.
    """
    if not cmarl_envs.is_available(task):
        return [Row(task, b, status="pending") for b in batch_sizes]
    rows = []
    for b in batch_sizes:
        row = Row(task, b)
        n_ours: int | None = None
        n_vmas: int | None = None
        for _ in range(budget.repeats):
            for k in range(max(len(workers), len(vmas_threads))):
                if k < len(workers) and workers[k] <= b:  # a worker needs at least one env
                    w = workers[k]
                    ours, n_ours = ours_rate(task, b, budget, seed, w)
                    row.ours_by[w] = max(ours, row.ours_by.get(w, 0.0))
                if with_vmas and task in VMAS_SCENARIOS and k < len(vmas_threads):
                    import torch

                    t = vmas_threads[k]
                    torch.set_num_threads(t)
                    vmas, n_vmas = vmas_rate(task, b, budget, seed)
                    row.vmas_by[t] = max(vmas, row.vmas_by.get(t, 0.0))
            if with_pz and b == 1:
                row.pettingzoo = max(pettingzoo_rate(task, budget, seed), row.pettingzoo or 0.0)
        row.agents = str(n_ours) if n_vmas in (None, n_ours) else f"{n_ours} (VMAS {n_vmas})"
        rows.append(row)
        print(f"  measured {task} B={b}", file=sys.stderr, flush=True)
    return rows


def verdict_big(rows: list[Row]) -> tuple[str, str]:
    """PASS / FAIL / n/a of one task against the B >= 1024 bars (issue 27), and the ratios that decided it.

    Two bars: one process against VMAS with one torch thread, and our best (any number of
    workers) against VMAS with two threads (or the most threads measured).
    """
    big = [r for r in rows if r.batch >= BIG_BATCH and r.status != "pending"]
    if not big or any(1 not in r.ours_by or 1 not in r.vmas_by for r in big):
        return "n/a", f"needs ours with 1 worker and VMAS with 1 thread at B >= {BIG_BATCH}"
    ratios = []
    for r in big:
        ratios.append((r.batch, "1 vs 1T", r.ours_by[1] / r.vmas_by[1]))
        most = max(r.vmas_by)
        if most > 1:
            ratios.append((r.batch, f"best vs {most}T", max(r.ours_by.values()) / r.vmas_by[most]))
    ok = all(x >= BAR_BIG for _, _, x in ratios)
    why = ", ".join(f"B={b} {how}: {x:.2f}x" for b, how, x in ratios) + f" (need {BAR_BIG:g}x)"
    return ("PASS" if ok else "FAIL"), why


def verdict(rows: list[Row]) -> tuple[str, str]:
    """PASS / FAIL / n/a of one task against the B = 8 and 64 bars (our best over VMAS's best), and the ratios."""
    if rows[0].status == "pending":
        return "pending", "module not written yet"

    def best(r: Row) -> float | None:
        return max(r.ours_by.values()) / max(r.vmas_by.values()) if r.ours_by and r.vmas_by else None

    by_batch = {r.batch: best(r) for r in rows}
    at_8, at_64 = by_batch.get(8), by_batch.get(64)
    if at_8 is None or at_64 is None:
        return "n/a", "needs VMAS rates at B = 8 and B = 64"
    ok = at_8 >= BAR_AT_8 and at_64 >= BAR_AT_64
    why = f"B=8: {at_8:.1f}x (need {BAR_AT_8:g}x), B=64: {at_64:.2f}x (need {BAR_AT_64:g}x)"
    return ("PASS" if ok else "FAIL"), why


# ----------------------------------------------------------------------------- printing
def fmt(x: float | None, digits: int = 0) -> str:
    return "" if x is None else f"{x:,.{digits}f}"


def table(headers: list[str], rows: list[list[str]], markdown: bool) -> str:
    """A Markdown table, or aligned plain text."""
    if markdown:
        lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
        return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])
    widths = [max(len(h), *(len(r[k]) for r in rows)) for k, h in enumerate(headers)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.rjust(w) if c[:1].isdigit() else c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join(lines)


def rate_headers(workers: list[int], threads: list[int]) -> list[str]:
    """The rate table's columns: the original ones for one worker count and one thread count."""
    if len(workers) == 1 and len(threads) == 1:
        return ["task", "B", "agents", "ours (env-steps/s)", "VMAS CPU (env-steps/s)", "ours/VMAS", "PettingZoo B=1"]
    heads = ["task", "B", "agents"] + [f"ours W={w}" for w in workers] + [f"VMAS {t}T" for t in threads]
    heads += [f"ours/VMAS at {c}" for c in workers if c in threads]
    if len(workers) > 1:
        heads.append(f"ours {workers[0]}->{workers[-1]} W")
    if len(threads) > 1:
        heads.append(f"VMAS {threads[0]}->{threads[-1]} T")
    return heads + ["PettingZoo B=1"]


def rate_rows(rows: list[Row], workers: list[int] = [1], threads: list[int] = [1]) -> list[list[str]]:  # noqa: B006
    out = []
    width = len(rate_headers(workers, threads))
    for r in rows:
        if r.status == "pending":
            out.append([r.task, str(r.batch), "", "pending"] + [""] * (width - 4))
            continue
        if len(workers) == 1 and len(threads) == 1:
            ratio = "" if r.ratio is None else f"{r.ratio:.1f}x"
            ours, vmas = r.ours_by.get(workers[0]), r.vmas_by.get(threads[0])
            out.append([r.task, str(r.batch), r.agents, fmt(ours), fmt(vmas), ratio, fmt(r.pettingzoo)])
            continue
        cells = [r.task, str(r.batch), r.agents] + [fmt(r.ours_by.get(w)) for w in workers]
        cells += [fmt(r.vmas_by.get(t)) for t in threads]
        cells += ["" if r.ratio_at(c) is None else f"{r.ratio_at(c):.2f}x" for c in workers if c in threads]
        for by, counts in ((r.ours_by, workers), (r.vmas_by, threads)):
            if len(counts) > 1:
                lo, hi = by.get(counts[0]), by.get(counts[-1])
                cells.append("" if not lo or hi is None else f"{hi / lo:.2f}x")
        out.append(cells + [fmt(r.pettingzoo)])
    return out


def micro_headers(workers: list[int], threads: list[int]) -> list[str]:
    """The µs-per-env-step table's columns: ours per worker count, VMAS per thread count."""
    return ["task", "B"] + [f"ours W={w}" for w in workers] + [f"VMAS {t}T" for t in threads]


def micro_rows(rows: list[Row], workers: list[int], threads: list[int]) -> list[list[str]]:
    """Microseconds per env-step (1e6 / rate) of every measured column."""

    def us(rate: float | None) -> str:
        return "" if not rate else f"{1e6 / rate:.2f}"

    return [
        [r.task, str(r.batch)] + [us(r.ours_by.get(w)) for w in workers] + [us(r.vmas_by.get(t)) for t in threads]
        for r in rows
        if r.status != "pending"
    ]


def version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "absent"


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine_line(vmas_threads: list[int]) -> str:
    pkgs = ", ".join(f"{d} {version(d)}" for d in ("numpy", "pymunk", "gymnasium", "pettingzoo", "vmas", "torch"))
    return (
        f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M UTC}; {os.cpu_count()} cores, {cpu_model()}; "
        f"Python {platform.python_version()}; {pkgs}; VMAS on CPU with torch.set_num_threads"
        f"({' / '.join(map(str, vmas_threads))}); load average {os.getloadavg()[0]:.2f}"
    )


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", nargs="+", default=None, help="physics task names (default: every one listed)")
    p.add_argument("--batch-sizes", nargs="+", type=int, default=[1, 8, 64], help="B values (default: 1 8 64)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--steps", type=int, default=None, help="timed steps per measurement")
    group.add_argument("--seconds", type=float, default=1.0, help="minimum timed duration per measurement (default 1)")
    p.add_argument("--repeats", type=int, default=3, help="measurements per rate; the best is kept (default 3)")
    p.add_argument(
        "--cap",
        type=float,
        default=float("inf"),
        help="with --steps, end a measurement after this many seconds (VMAS's passage at B = 4096 takes minutes)",
    )
    p.add_argument(
        "--workers",
        nargs="+",
        type=int,
        default=[1],
        help="worker processes for ours (make_vec num_workers; default 1: one process); several to compare",
    )
    p.add_argument(
        "--vmas-threads",
        nargs="+",
        type=int,
        default=None,
        help="torch threads for VMAS (default: the --workers counts, so 1 as the note's figures)",
    )
    p.add_argument(
        "--breakdown",
        type=int,
        default=0,
        metavar="STEPS",
        help="also time STEPS steps of ours per task, B and worker count, with CPU time per process",
    )
    p.add_argument(
        "--parts",
        type=int,
        default=0,
        metavar="STEPS",
        help="also split STEPS steps of ours (one process) per task and B into where the time goes",
    )
    p.add_argument("--memory", action="store_true", help="also measure bytes per env at the largest B, ours and VMAS")
    p.add_argument("--no-vmas", action="store_true", help="skip VMAS even when it is installed")
    p.add_argument("--no-pettingzoo", action="store_true", help="skip the PettingZoo ParallelEnv column")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--markdown", action="store_true", help="print Markdown tables, ready for docs/benchmarks.md")
    args = p.parse_args(argv)
    known = cmarl_envs.list_envs("physics")
    for name in args.tasks or []:
        if name not in known:
            p.error(f"unknown physics task {name!r}; choose from {known}")
    if any(b < 1 for b in args.batch_sizes):
        p.error(f"--batch-sizes {args.batch_sizes}: every B must be at least 1")
    if args.repeats < 1:
        p.error(f"--repeats {args.repeats}: expected at least 1")
    if args.steps is not None and args.steps < 1:
        p.error(f"--steps {args.steps}: expected at least 1")
    if args.parts < 0:
        p.error(f"--parts {args.parts}: expected a number of steps, at least 0")
    if any(w < 1 for w in args.workers):
        p.error(f"--workers {args.workers}: every count must be at least 1")
    if args.vmas_threads is None:
        args.vmas_threads = list(args.workers)
    if any(t < 1 for t in args.vmas_threads):
        p.error(f"--vmas-threads {args.vmas_threads}: every count must be at least 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    with_vmas = not args.no_vmas and vmas_available()
    budget = Budget(args.steps, args.seconds, args.repeats, args.cap)
    rows: list[Row] = []
    for task in args.tasks or cmarl_envs.list_envs("physics"):
        rows += measure(
            task,
            args.batch_sizes,
            budget,
            args.seed,
            with_vmas,
            not args.no_pettingzoo,
            args.workers,
            args.vmas_threads,
        )

    how = f"{args.steps} steps" if args.steps is not None else f"at least {args.seconds:g} s"
    if args.steps is not None and args.cap != float("inf"):
        how += f" (or {args.cap:g} s, whichever comes first)"
    print(f"Machine: {machine_line(args.vmas_threads)}")
    print(
        f"Workload: random Discrete(9) actions, {how} per measurement after {WARMUP_STEPS} warm-up steps, "
        f"best of {args.repeats}; ours autoresets, VMAS never resets."
    )
    if not with_vmas:
        print("VMAS: not measured (" + ("--no-vmas" if args.no_vmas else "not installed: pip install vmas") + ")")
    print()
    headers = rate_headers(args.workers, args.vmas_threads)
    print(table(headers, rate_rows(rows, args.workers, args.vmas_threads), args.markdown))
    print()
    tasks = list(dict.fromkeys(r.task for r in rows))
    if any(b < BIG_BATCH for b in args.batch_sizes):
        verdicts = [[task, *verdict([r for r in rows if r.task == task])] for task in tasks]
        print(f"Bar: B=8 at least {BAR_AT_8:g}x VMAS, B=64 at least {BAR_AT_64:g}x VMAS (our best over VMAS's best)")
        print(table(["task", "bar", "ratios"], verdicts, args.markdown))
    if any(b >= BIG_BATCH for b in args.batch_sizes):
        verdicts = [[task, *verdict_big([r for r in rows if r.task == task])] for task in tasks]
        print(f"Bar: B>={BIG_BATCH} at least {BAR_BIG:g}x VMAS, one process against 1 thread and our best against 2")
        print(table(["task", "bar", "ratios"], verdicts, args.markdown))
    print()
    print("Microseconds per env-step (1e6 / the rates above)")
    micro = micro_rows(rows, args.workers, args.vmas_threads)
    print(table(micro_headers(args.workers, args.vmas_threads), micro, args.markdown))
    if args.parts:
        lines = [parts(task, b, args.parts, args.seed) for task in tasks for b in args.batch_sizes]
        print()
        where = f"{args.parts} steps after {WARMUP_STEPS} warm-up"
        print(f"Where an env-step's time goes in ours, one process ({where}), µs")
        print(table(["task", "B", *PARTS], lines, args.markdown))
    if args.memory:
        big = max(args.batch_sizes)
        lines = [memory_row(task, big, args.seed, with_vmas) for task in tasks]
        print()
        print(f"Bytes per env at B = {big} (resident memory after building and 20 steps, less before, over B)")
        print(table(["task", "B", "ours", "VMAS"], lines, args.markdown))
    if args.breakdown:
        lines = [
            breakdown(task, b, w, args.breakdown, args.seed)
            for task in tasks
            for b in args.batch_sizes
            for w in args.workers
            if w <= b
        ]
        print()
        print(f"Where a step's time goes ({args.breakdown} steps after {WARMUP_STEPS} warm-up, ms per step)")
        headers = ["task", "B", "W", "wall", "CPU here", "CPU per worker"]
        print(table(headers, lines, args.markdown))
    return 0


if __name__ == "__main__":
    sys.exit(main())
