"""Win, loss and timeout rates of a scripted focus-fire policy on the skirmish 5_vs_5 scenarios.

The policy, written here on the battle's arrays so that it means the same on every version
of the simulator: every live agent attacks the allowed (masked-in) enemy with the least
health plus shield; with none in range it moves toward the closest living enemy (the
cardinal direction most aligned with it, if the mask allows it, else it stops); a medivac
heals the allowed ally missing the most health (its health at the episode's start minus
its health now), else moves like the others. It sees the whole battle state, so it is a
yardstick of how hard the enemy is, not a decentralised policy.

Each scenario plays ``--episodes`` ``"train"`` episodes (seeds ``0 .. episodes - 1``) as one
batch of the compiled task, under the default time limit (200 steps). An episode is a win
when the enemy has no unit left but medivacs and the allies do, a loss when it ends
otherwise before the limit, a timeout when the limit truncates it.

Usage::

    python benchmarks/skirmish_scripted.py
    python benchmarks/skirmish_scripted.py --episodes 50 --scenarios terran_5_vs_5
    python benchmarks/skirmish_scripted.py --env-kwargs '{"difficulty": "normal"}'

``--env-kwargs`` (a JSON object) goes to the task's constructor, so the script runs against
older versions of the package too (``PYTHONPATH=<a git archive of an older commit>``). With
``{"smacv2_observation_quirk": true}`` it also reports the share of live agent-steps in
which the quirk hides at least one enemy the agent sees (the policy reads the battle state,
so its results do not change).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.core.engine import ContextualBatch
from cmarl_envs.skirmish.env import SkirmishTask
from cmarl_envs.skirmish.units import MEDIVAC

SCENARIOS = ("protoss_5_vs_5", "terran_5_vs_5", "zerg_5_vs_5")
N_MOVES = 6  # no-op, stop, north, south, east, west
#: unit vectors of the moves north, south, east, west.
DIRECTIONS = np.array([[0.0, 1.0], [0.0, -1.0], [1.0, 0.0], [-1.0, 0.0]])


def focus_fire(task: SkirmishTask, full_hp: NDArray[np.float64]) -> NDArray[np.int64]:
    """``[B, n]`` actions in entity order: focus fire, else advance; medivacs heal.

    :param full_hp: ``[B, U]`` every unit's health at the episode's start (its maximum).
    """
    bt, n = task.battle, task.n_allies
    mask = task.action_mask().astype(bool)  # [B, n, A], entity order
    m = bt.hp.shape[1] - n
    alive = bt.hp > 0
    medivac = bt.utype[:, :n] == MEDIVAC.index
    left = (bt.hp + bt.shield)[:, n:]  # [B, m]
    attack_slots = mask[:, :, N_MOVES : N_MOVES + m]
    weakest = np.where(attack_slots, left[:, None, :], np.inf).argmin(2)
    missing = (full_hp - bt.hp)[:, :n]  # [B, n]
    heal_slots = mask[:, :, N_MOVES : N_MOVES + n]
    patient = np.where(heal_slots, missing[:, None, :], -1.0).argmax(2)
    dx = bt.pos[:, None, n:, :] - bt.pos[:, :n, None, :]  # [B, n, m, 2]
    dist = np.sqrt((dx * dx).sum(-1))
    closest = np.where(alive[:, None, n:], dist, np.inf).argmin(2)  # [B, n]
    to = np.take_along_axis(dx, closest[:, :, None, None], 2)[:, :, 0]  # [B, n, 2]
    move = 2 + (to[:, :, None, :] * DIRECTIONS[None, None]).sum(-1).argmax(2)
    move_ok = np.take_along_axis(mask, move[..., None], 2)[..., 0]
    act = np.where(move_ok, move, 1)
    act = np.where(~medivac & attack_slots.any(2), N_MOVES + weakest, act)
    act = np.where(medivac & heal_slots.any(2), N_MOVES + patient, act)
    return np.where(alive[:, :n], act, 0).astype(np.int64)


def play(scenario: str, episodes: int, env_kwargs: dict) -> dict[str, float]:
    """Play ``episodes`` train episodes of ``scenario`` at once; the outcome rates."""
    task = SkirmishTask(episodes, scenario=scenario, **env_kwargs)
    engine = ContextualBatch(task, context_distribution="train")
    engine.reset(np.arange(episodes), seeds=list(range(episodes)))
    full_hp = task.battle.hp.copy()
    won = np.zeros(episodes, bool)
    lost = np.zeros(episodes, bool)
    timeout = np.zeros(episodes, bool)
    length = np.zeros(episodes, np.int64)
    hidden = agent_steps = 0
    quirk = bool(env_kwargs.get("smacv2_observation_quirk", False))
    while not engine.done.all():
        before = engine.done.copy()
        engine.step(task.by_agent(focus_fire(task, full_hp)))
        if quirk:
            h, live = _quirk_hidden(task, ~before)
            hidden, agent_steps = hidden + h, agent_steps + live
        ended = engine.done & ~before
        won |= ended & task._won
        lost |= ended & engine.terminated & ~task._won
        timeout |= ended & engine.truncated
        length[ended] = engine.steps[ended]
    return {
        "win": float(won.mean()),
        "loss": float(lost.mean()),
        "timeout": float(timeout.mean()),
        "mean_length": float(length.mean()),
        "quirk_hidden": hidden / agent_steps if agent_steps else float("nan"),
    }


def _quirk_hidden(task: SkirmishTask, live_envs: NDArray[np.bool_]) -> tuple[int, int]:
    """``(agent-steps losing a visible enemy to SMACv2's quirk, live agent-steps)`` of this step."""
    from cmarl_envs.skirmish.sim import SIGHT  # only versions with the quirk get here

    bt, n = task.battle, task.n_allies
    alive = bt.hp > 0
    d = bt.pos[:, n:, None, :] - bt.pos[:, None, :n, :]  # [B, m, n, 2]
    visible = alive[:, None, :n] & alive[:, n:, None] & (np.sqrt((d * d).sum(-1)) < SIGHT[bt.utype[:, None, :n]])
    m = bt.hp.shape[1] - n
    before_cut = np.arange(m)[None, :, None] < task.cut[:, None, :]  # [B, m, n]
    lost = (visible & before_cut).any(1) & live_envs[:, None]  # [B, n]
    return int(lost.sum()), int((alive[:, :n] & live_envs[:, None]).sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=200, help="episodes per scenario (one batch)")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), help="scenario names")
    parser.add_argument("--env-kwargs", default="{}", help="JSON object of SkirmishTask keyword arguments")
    args = parser.parse_args()
    if args.episodes < 1:
        raise SystemExit(f"--episodes={args.episodes}: expected a positive number")
    env_kwargs = json.loads(args.env_kwargs)
    if not isinstance(env_kwargs, dict):
        raise SystemExit(f"--env-kwargs={args.env_kwargs!r}: expected a JSON object")
    print(f"{args.episodes} train episodes per scenario, seeds 0..{args.episodes - 1}, env kwargs {env_kwargs}")
    quirk = bool(env_kwargs.get("smacv2_observation_quirk", False))
    header = "| scenario | win | loss | timeout | mean length (steps) | seconds |"
    print(header + (" quirk-hidden agent-steps |" * quirk))
    print("|---|---|---|---|---|---|" + ("---|" * quirk))
    for scenario in args.scenarios:
        t0 = time.perf_counter()
        r = play(scenario, args.episodes, env_kwargs)
        sec = time.perf_counter() - t0
        print(
            f"| {scenario} | {100 * r['win']:.1f} % | {100 * r['loss']:.1f} % | {100 * r['timeout']:.1f} % "
            f"| {r['mean_length']:.1f} | {sec:.1f} |" + (f" {100 * r['quirk_hidden']:.1f} % |" * quirk)
        )


if __name__ == "__main__":
    main()
