"""Roll out one episode of a physics task and save it as an animated GIF.

Each frame is the env's ``render()`` with ``render_mode="rgb_array"`` (Pillow, no display);
agents act at random (seeded) or, with ``--policy zero``, stay still. Pillow stores
consecutive identical frames once, with their durations summed: a still scene makes a
GIF of one frame that lasts the whole episode.

Usage::

    python examples/render_gif.py --task balance                  # -> outputs/balance.gif
    python examples/render_gif.py --all --policy zero             # every physics task
    python examples/render_gif.py --task wheel --max-cycles 20 --out /tmp/wheel.gif
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

import cmarl_envs
from cmarl_envs.core.registry import task_module

DEFAULT_OUT = "outputs/{task}.gif"


def zero_action(space: Any) -> Any:
    """The "stay" action: 0 for ``Discrete``, the zero vector for ``Box``."""
    return np.zeros(space.shape, space.dtype) if space.shape else 0


def rollout_frames(
    task: str, policy: str = "random", seed: int = 0, max_cycles: int | None = None
) -> tuple[list[np.ndarray], float]:
    """The frames of one episode (the reset frame, then one per step) and its team return.

    :param task: a physics task name.
    :param policy: ``"random"`` (each agent's action space, seeded) or ``"zero"``.
    :param seed: the episode's seed.
    :param max_cycles: the time limit (the task's default when ``None``).
    """
    env = cmarl_envs.make(task, render_mode="rgb_array", max_cycles=max_cycles)
    env.reset(seed=seed)
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(seed + i)
    frames, total = [env.render()], 0.0
    while env.agents:
        if policy == "zero":
            actions = {a: zero_action(env.action_space(a)) for a in env.agents}
        else:
            actions = {a: env.action_space(a).sample() for a in env.agents}
        _, rewards, _, _, _ = env.step(actions)
        total += float(next(iter(rewards.values())))
        frames.append(env.render())
    env.close()
    return frames, total


def save_gif(frames: list[np.ndarray], path: Path, fps: float) -> None:
    """Write ``frames`` (``HxWx3`` uint8) as a looping GIF at ``fps`` frames per second."""
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description="Save one episode of a cmarl physics task as an animated GIF")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--task", default="balance", choices=cmarl_envs.list_envs("physics"))
    which.add_argument("--all", action="store_true", help="every physics task whose module imports")
    p.add_argument("--policy", choices=("random", "zero"), default="random")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-cycles", type=int, default=None, help="episode time limit (default: the task's)")
    p.add_argument("--fps", type=float, default=None, help="GIF frame rate (default: the env's render_fps)")
    p.add_argument("--out", default=DEFAULT_OUT, help="output path; '{task}' is replaced (default outputs/{task}.gif)")
    args = p.parse_args(argv)
    if args.all and "{task}" not in args.out:
        p.error(f"--all writes one GIF per task: --out must contain '{{task}}', got {args.out!r}")
    if args.max_cycles is not None and args.max_cycles < 1:
        p.error(f"--max-cycles {args.max_cycles}: expected at least 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    tasks = cmarl_envs.list_envs("physics") if args.all else [args.task]
    for task in tasks:
        if not cmarl_envs.is_available(task):
            print(f"{task}: skipped (its module is not written yet)")
            continue
        frames, total = rollout_frames(task, args.policy, args.seed, args.max_cycles)
        fps = args.fps or task_module(task).task_class.render_fps
        out = Path(args.out.replace("{task}", task))
        save_gif(frames, out, fps)
        print(f"{task}: return {total:.3f} over {len(frames) - 1} steps ({args.policy} policy) -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
