"""Sizes checked against the memory this machine has, before anything of that size is built.

A batch of ``num_envs`` episodes, or an episode of ``n_agents`` agents, needs memory in
proportion (or, for pymunk worlds whose bodies overlap, in proportion to the square of the
bodies). Asked for more than the machine holds, pymunk dies with SIGSEGV and numpy raises a
bare ``MemoryError`` deep in a constructor; :func:`check_fits` refuses such a size first, with
the estimate, the memory available and the largest size that fits.

The estimates are deliberately rough (measured on Linux, CPython 3.11, pymunk 7, numpy 2:
``num_envs=2000`` batches of every task, and the physics tasks up to 4,000 agents) and lean
low, so that a size which fits is not refused: they catch the sizes that cannot fit, not the
last gigabyte. Where the machine does not say how much memory is free, nothing is refused.
Set the environment variable ``CMARL_SKIP_MEMORY_CHECK=1`` to skip the check (for instance
where memory is overcommitted on purpose).
"""

from __future__ import annotations

import os

#: bytes of bookkeeping per env in :class:`~cmarl_envs.core.engine.ContextualBatch` (its
#: context sampler, generator, context dict and counters), measured about 2.7 kB.
ENGINE_BYTES_PER_ENV = 2_500
#: copies of the observation, state and mask arrays that a step makes (task, agent order,
#: shown context, float32, the vector env's output), measured six to nine.
ARRAY_COPIES = 6
#: the environment variable that turns the check off.
SKIP_VARIABLE = "CMARL_SKIP_MEMORY_CHECK"


def available_bytes() -> int | None:
    """The memory this process can still take: Linux's ``MemAvailable`` plus free swap, or
    the free physical pages elsewhere; ``None`` where the system does not say."""
    try:
        with open("/proc/meminfo") as f:
            fields = dict(line.split(":", 1) for line in f if ":" in line)
        kb = int(fields["MemAvailable"].split()[0]) + int(fields.get("SwapFree", "0 kB").split()[0])
        return kb * 1024
    except (OSError, KeyError, ValueError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def format_bytes(n: float) -> str:
    """``n`` bytes as ``"3.1 GB"`` (decimal units)."""
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError("unreachable")


def array_bytes_per_env(n_agents: int, obs_dim: int, state_dim: int, n_actions: int) -> float:
    """What one env's observations, state, masks and per-agent numbers take over a step."""
    floats = n_agents * obs_dim + state_dim + 4 * n_agents  # + rewards, actions, permutation
    return ARRAY_COPIES * 4.0 * floats + 2 * n_agents * n_actions  # masks: int8, twice


def check_fits(num_envs: int, bytes_per_env: float, sizes: str = "", available: int | None = None) -> float:
    """Refuse ``num_envs`` envs of ``bytes_per_env`` bytes each where the machine cannot hold them.

    :param num_envs: the number of envs about to be built.
    :param bytes_per_env: the estimate for one env.
    :param sizes: the other arguments the estimate depends on, for the message
        (``"n_agents=100000"``).
    :param available: the memory to compare with (default :func:`available_bytes`).
    :return: the estimate for all of them, in bytes.
    :raises ValueError: when the estimate exceeds the memory available, with both figures.
    """
    total = float(num_envs) * float(bytes_per_env)
    if os.environ.get(SKIP_VARIABLE, "") not in ("", "0"):
        return total
    free = available_bytes() if available is None else available
    if free is None or total <= free:
        return total
    fit = int(free // bytes_per_env) if bytes_per_env > 0 else num_envs
    if num_envs == 1 and sizes:  # one episode (a ParallelEnv): its sizes are the arguments at fault
        what = f"{sizes} needs about {format_bytes(total)} of memory for one env"
    else:
        with_sizes = f" with {sizes}" if sizes else ""
        each = format_bytes(bytes_per_env)
        what = f"num_envs={num_envs}{with_sizes} needs about {format_bytes(total)} of memory ({each} per env)"
    expected = f"at most about {fit} envs of these sizes" if fit else "smaller sizes: not one env of these sizes fits"
    raise ValueError(
        f"{what}, more than the {format_bytes(free)} available on this machine: expected {expected} "
        f"({SKIP_VARIABLE}=1 skips this check)"
    )
