"""Env-steps per second of the skirmish family, beside JaxMARL's SMAX on the CPU in the same run.

Ours: B battles of ``protoss_5_vs_5`` and ``protoss_10_vs_10`` stepped in one process through
``gymnasium.make_vec("cmarl_envs/<Name>-v0", num_envs=B)`` (the native
:class:`~cmarl_envs.core.vector.BatchedJointVectorEnv`), from a plain Python loop with
random valid actions (drawn from each step's action mask), autoreset included.

SMAX: ``HeuristicEnemySMAX`` on ``smacv2_5_units`` and ``smacv2_10_units`` with the same B,
random valid actions drawn in JAX, three ways: its vmapped ``step`` called eagerly from a
Python loop ("python"; slow, it dispatches every op: a run takes several minutes), the
same step under ``jax.jit`` called from a Python loop ("jit-step"), and ``--scan-steps``
steps compiled into one ``jax.lax.scan`` ("scan", its best case; compile time excluded).
``jaxmarl`` pins an older gymnasium, so SMAX runs in a virtual environment of its own:
``--smax-venv PATH`` (default ``~/.cache/cmarl/smax-venv``), created with
``pip install jaxmarl`` on first use. ``--no-smax`` skips it.

The issue's bar: at B = 8 ours from a Python loop at least matches SMAX's scan, and beats
SMAX stepped from Python by 50 times.

Usage::

    python benchmarks/skirmish_throughput.py
    python benchmarks/skirmish_throughput.py --seconds 1 --no-smax
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import subprocess
import sys
import time
from datetime import datetime, timezone

import gymnasium
import numpy as np

import cmarl_envs  # noqa: F401  (registers the ids)
from cmarl_envs.core.registry import gym_id

OURS = ("protoss_5_vs_5", "protoss_10_vs_10")
SMAX_OF = {"protoss_5_vs_5": "smacv2_5_units", "protoss_10_vs_10": "smacv2_10_units"}
BATCHES = (1, 8, 64)

SMAX_SCRIPT = r"""
import json, sys, time
import jax, jax.numpy as jnp
from jaxmarl.environments.smax import HeuristicEnemySMAX, map_name_to_scenario

maps, batches = sys.argv[1].split(","), [int(b) for b in sys.argv[2].split(",")]
seconds, scan_steps = float(sys.argv[3]), int(sys.argv[4])
out = {}
for name in maps:
    env = HeuristicEnemySMAX(scenario=map_name_to_scenario(name))
    for B in batches:
        def one(carry, _):
            key, state = carry
            key, k_act, k_step = jax.random.split(key, 3)
            avail = jax.vmap(env.get_avail_actions)(state)
            ks = jax.random.split(k_act, len(env.agents))
            logits = {a: jnp.log(avail[a].astype(jnp.float32)) for a in env.agents}
            actions = {a: jax.random.categorical(ks[i], logits[a]) for i, a in enumerate(env.agents)}
            _, state, _, _, _ = jax.vmap(env.step)(jax.random.split(k_step, B), state, actions)
            return (key, state), None
        _, state = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), B))
        carry = (jax.random.PRNGKey(1), state)
        rates = {}
        for label, fn in (("python", lambda c: one(c, None)[0]), ("jit-step", jax.jit(lambda c: one(c, None)[0]))):
            carry = fn(carry); jax.block_until_ready(carry)
            n, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds:
                carry = fn(carry); n += 1
            jax.block_until_ready(carry)
            rates[label] = B * n / (time.perf_counter() - t0)
        scan = jax.jit(lambda c: jax.lax.scan(one, c, None, length=scan_steps)[0])
        carry = scan(carry); jax.block_until_ready(carry)
        t0 = time.perf_counter(); carry = scan(carry); jax.block_until_ready(carry)
        rates["scan"] = B * scan_steps / (time.perf_counter() - t0)
        out[f"{name}/{B}"] = rates
print(json.dumps({"jax": jax.__version__, "rates": out}))
"""


def ours(name: str, B: int, seconds: float) -> float:
    """Env-steps per second of ``name`` at batch ``B`` from a Python loop, random valid actions."""
    vec = gymnasium.make_vec(gym_id(name), num_envs=B)
    obs, _ = vec.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, *_ = vec.step((rng.random(obs["action_mask"].shape) * obs["action_mask"]).argmax(-1))
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        mask = obs["action_mask"]
        obs, *_ = vec.step((rng.random(mask.shape) * mask).argmax(-1))
        n += 1
    return B * n / (time.perf_counter() - t0)


def smax_python(venv: pathlib.Path) -> pathlib.Path:
    """The SMAX environment's interpreter, creating the environment on first use."""
    python = venv / "bin" / "python"
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", "jaxmarl"], check=True)
    return python


def smax(venv: pathlib.Path, seconds: float, scan_steps: int) -> dict:
    maps = ",".join(SMAX_OF[n] for n in OURS)
    batches = ",".join(str(b) for b in BATCHES)
    cmd = [str(smax_python(venv)), "-c", SMAX_SCRIPT, maps, batches, str(seconds), str(scan_steps)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env={"JAX_PLATFORMS": "cpu", "PATH": ""})
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="timing window per measurement")
    parser.add_argument("--scan-steps", type=int, default=200, help="steps compiled into SMAX's scan")
    parser.add_argument("--smax-venv", type=pathlib.Path, default=pathlib.Path.home() / ".cache/cmarl/smax-venv")
    parser.add_argument("--no-smax", action="store_true", help="time ours only")
    args = parser.parse_args()
    print(f"# {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.processor() or platform.machine()}")
    rates = {(n, B): ours(n, B, args.seconds) for n in OURS for B in BATCHES}
    peer = None if args.no_smax else smax(args.smax_venv, args.seconds, args.scan_steps)
    header = "| scenario | B | ours | SMAX python | SMAX jit-step | SMAX scan | ours / python | ours / scan |"
    print(header + "\n|" + "---|" * 8)
    for (n, B), r in rates.items():
        if peer is None:
            print(f"| {n} | {B} | {r:,.0f} | | | | | |")
            continue
        s = peer["rates"][f"{SMAX_OF[n]}/{B}"]
        print(
            f"| {n} vs {SMAX_OF[n]} | {B} | {r:,.0f} | {s['python']:,.1f} | {s['jit-step']:,.0f} | {s['scan']:,.0f} "
            f"| {r / s['python']:.1f}x | {r / s['scan']:.2f}x |"
        )
    if peer is not None:
        print(f"(jax {peer['jax']}, CPU)")


if __name__ == "__main__":
    main()
