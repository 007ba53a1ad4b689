"""Env-steps per second of the physics tasks, beside VMAS on the CPU in the same run.

For each physics task and batch size B, B episodes are stepped in one process through
``gymnasium.make_vec("cmarl_envs/<Name>-v0", num_envs=B)`` (the native
:class:`~cmarl_envs.core.vector.BatchedJointVectorEnv`) with random discrete actions drawn
ahead of time. When ``vmas`` is importable, VMAS runs the same scenario with the same
scenario kwargs, batch size and action type (``Discrete(9)``) on the CPU, with
``torch.set_num_threads(1)`` unless ``--vmas-threads`` says otherwise. The PettingZoo
``ParallelEnv`` (dict API, one episode) is timed too, as an extra column.

Workload, timed after ``reset`` and a short warm-up: env-steps = B * steps. Ours resets
finished episodes itself (autoreset, at each task's default ``max_cycles``); VMAS is
stepped as it comes (``max_steps=None``, its default infinite horizon), so it never pays
for a reset. Each rate is the best of ``--repeats`` measurements, ours and VMAS taken in
turn, since a shared machine's load comes and goes.

The project's bar: at B = 8 at least 10x VMAS's CPU rate on every task, and at B = 64 not
slower than VMAS.

Usage::

    python benchmarks/physics_throughput.py                      # every task, B = 1, 8, 64
    python benchmarks/physics_throughput.py --tasks balance --seconds 5 --markdown
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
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
POOL = 256  # pre-drawn action batches, cycled through
WARMUP_STEPS = 10


@dataclass
class Budget:
    """A fixed number of timed steps, or (when ``steps`` is ``None``) a minimum duration, per repeat."""

    steps: int | None
    seconds: float
    repeats: int = 1


@dataclass
class Row:
    """One measurement: rates in env-steps per second (``None``: not measured)."""

    task: str
    batch: int
    ours: float | None = None
    vmas: float | None = None
    pettingzoo: float | None = None
    agents: str = ""
    status: str = ""

    @property
    def ratio(self) -> float | None:
        return None if self.ours is None or not self.vmas else self.ours / self.vmas


def loop_rate(step: Callable[[int], object], budget: Budget) -> float:
    """Loop iterations per second of ``step(t)``, after ``WARMUP_STEPS`` untimed ones."""
    for t in range(WARMUP_STEPS):
        step(t)
    start = time.perf_counter()
    done = 0
    if budget.steps is not None:
        for done in range(1, budget.steps + 1):
            step(done)
    else:
        while time.perf_counter() - start < budget.seconds:
            done += 1
            step(done)
    return done / (time.perf_counter() - start)


# ----------------------------------------------------------------------------- the three envs
def ours_rate(task: str, batch: int, budget: Budget, seed: int) -> tuple[float, int]:
    """Env-steps/s of the native vector env, and its number of agents."""
    env = gymnasium.make_vec(gym_id(task), num_envs=batch)
    env.reset(seed=seed)
    nvec = env.single_action_space.nvec  # MultiDiscrete([A] * n)
    pool = np.random.default_rng(seed).integers(0, nvec, size=(POOL, batch, len(nvec)))
    rate = loop_rate(lambda t: env.step(pool[t % POOL]), budget)
    env.close()
    return batch * rate, len(nvec)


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


# ----------------------------------------------------------------------------- running
def vmas_available() -> bool:
    try:
        import vmas  # noqa: F401
    except ImportError:
        return False
    return True


def measure(task: str, batch_sizes: list[int], budget: Budget, seed: int, with_vmas: bool, with_pz: bool) -> list[Row]:
    """Every row of one task (one per batch size); each rate is the best of ``budget.repeats``.

    Ours and VMAS alternate within each repeat, so a load spike on a shared machine hits
    both rather than one.
    """
    if not cmarl_envs.is_available(task):
        return [Row(task, b, status="pending") for b in batch_sizes]
    rows = []
    for b in batch_sizes:
        row = Row(task, b)
        for _ in range(budget.repeats):
            ours, n_ours = ours_rate(task, b, budget, seed)
            row.ours, row.agents = max(ours, row.ours or 0.0), str(n_ours)
            if with_vmas and task in VMAS_SCENARIOS:
                vmas, n_vmas = vmas_rate(task, b, budget, seed)
                row.vmas = max(vmas, row.vmas or 0.0)
                if n_vmas != n_ours:
                    row.agents = f"{n_ours} (VMAS {n_vmas})"
            if with_pz and b == 1:
                row.pettingzoo = max(pettingzoo_rate(task, budget, seed), row.pettingzoo or 0.0)
        rows.append(row)
        print(f"  measured {task} B={b}", file=sys.stderr, flush=True)
    return rows


def verdict(rows: list[Row]) -> tuple[str, str]:
    """PASS / FAIL / n/a of one task against the bar, and the ratios that decided it."""
    if rows[0].status == "pending":
        return "pending", "module not written yet"
    by_batch = {r.batch: r.ratio for r in rows}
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


def rate_rows(rows: list[Row]) -> list[list[str]]:
    out = []
    for r in rows:
        if r.status == "pending":
            out.append([r.task, str(r.batch), "", "pending", "", "", ""])
            continue
        ratio = "" if r.ratio is None else f"{r.ratio:.1f}x"
        out.append([r.task, str(r.batch), r.agents, fmt(r.ours), fmt(r.vmas), ratio, fmt(r.pettingzoo)])
    return out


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


def machine_line(vmas_threads: int) -> str:
    import os

    pkgs = ", ".join(f"{d} {version(d)}" for d in ("numpy", "pymunk", "gymnasium", "pettingzoo", "vmas", "torch"))
    return (
        f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M UTC}; {os.cpu_count()} cores, {cpu_model()}; "
        f"Python {platform.python_version()}; {pkgs}; VMAS on CPU with torch.set_num_threads({vmas_threads})"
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
        "--vmas-threads", type=int, default=1, help="torch threads for VMAS (default 1, as the note's figures)"
    )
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
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    with_vmas = not args.no_vmas and vmas_available()
    if with_vmas:
        import torch

        torch.set_num_threads(args.vmas_threads)
    budget = Budget(args.steps, args.seconds, args.repeats)
    rows: list[Row] = []
    for task in args.tasks or cmarl_envs.list_envs("physics"):
        rows += measure(task, args.batch_sizes, budget, args.seed, with_vmas, not args.no_pettingzoo)

    how = f"{args.steps} steps" if args.steps is not None else f"at least {args.seconds:g} s"
    print(f"Machine: {machine_line(args.vmas_threads)}")
    print(
        f"Workload: random Discrete(9) actions, {how} per measurement after {WARMUP_STEPS} warm-up steps, "
        f"best of {args.repeats}; ours autoresets, VMAS never resets."
    )
    if not with_vmas:
        print("VMAS: not measured (" + ("--no-vmas" if args.no_vmas else "not installed: pip install vmas") + ")")
    print()
    headers = ["task", "B", "agents", "ours (env-steps/s)", "VMAS CPU (env-steps/s)", "ours/VMAS", "PettingZoo B=1"]
    print(table(headers, rate_rows(rows), args.markdown))
    print()
    verdicts = []
    for task in dict.fromkeys(r.task for r in rows):
        verdicts.append([task, *verdict([r for r in rows if r.task == task])])
    print(f"Bar: B=8 at least {BAR_AT_8:g}x VMAS, B=64 at least {BAR_AT_64:g}x VMAS")
    print(table(["task", "bar", "ratios"], verdicts, args.markdown))
    return 0


if __name__ == "__main__":
    sys.exit(main())
