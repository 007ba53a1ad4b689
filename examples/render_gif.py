"""Roll out one episode of a cmarl task and save it as an animated GIF.

Each frame is the env's ``render()`` with ``render_mode="rgb_array"`` (Pillow, no display,
no sumo-gui). Agents act at random (seeded, within their action masks), stay still
(``--policy zero``), or follow a saved ``caid_algo`` model greedily (``--model PATH``).
Pillow stores consecutive identical frames once, with their durations summed: a still
scene makes a GIF of one frame that lasts the whole episode.

Usage::

    python examples/render_gif.py --task balance                  # -> outputs/balance.gif
    python examples/render_gif.py --all --max-cycles 40           # one task of every family, and every physics task
    python examples/render_gif.py --task protoss_5_vs_5 --model outputs/caid_protoss_5_vs_5.zip
    python examples/render_gif.py --task wheel --render-context --out /tmp/wheel.gif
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
#: ``--all``: every physics task and one task of each other family.
ALL_TASKS = (*cmarl_envs.list_envs("physics"), "protoss_5_vs_5", "traffic_grid3x4")
ALGORITHMS = ("CAID", "QMIX", "VDN", "QPLEX")


def zero_action(space: Any) -> Any:
    """The "stay" action: 0 for ``Discrete``, the zero vector for ``Box``."""
    return np.zeros(space.shape, space.dtype) if space.shape else 0


def random_action(space: Any, mask: np.ndarray | None) -> Any:
    """A uniform action among those ``mask`` allows (any action when there is no mask)."""
    return space.sample(mask) if mask is not None else space.sample()


def rollout_frames(
    task: str,
    policy: str = "random",
    seed: int = 0,
    max_cycles: int | None = None,
    render_context: bool = False,
) -> tuple[list[np.ndarray], float]:
    """The frames of one episode (the reset frame, then one per step) and its team return.

    :param task: a task name (``cmarl_envs.list_envs()``).
    :param policy: ``"random"`` (each agent's action space within its mask, seeded) or ``"zero"``.
    :param seed: the episode's seed.
    :param max_cycles: the time limit (the task's default when ``None``).
    :param render_context: caption every frame with the episode's context.
    """
    env = cmarl_envs.make(task, render_mode="rgb_array", max_cycles=max_cycles, render_context=render_context)
    _, infos = env.reset(seed=seed)
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(seed + i)
    frames, total = [env.render()], 0.0
    while env.agents:
        if policy == "zero":
            actions = {a: zero_action(env.action_space(a)) for a in env.agents}
        else:
            actions = {a: random_action(env.action_space(a), infos[a].get("action_mask")) for a in env.agents}
        _, rewards, _, _, infos = env.step(actions)
        total += float(next(iter(rewards.values())))
        frames.append(env.render())
    env.close()
    return frames, total


def model_frames(
    task: str,
    model_path: str,
    algorithm: str = "CAID",
    seed: int = 0,
    max_cycles: int | None = None,
    render_context: bool = False,
) -> tuple[list[np.ndarray], float]:
    """The frames and team return of one greedy episode of a saved ``caid_algo`` model on ``task``.

    :param model_path: a file written by ``model.save``.
    :param algorithm: the model's class, one of :data:`ALGORITHMS`.
    """
    import caid_algo
    from cmarl_envs.wrappers import JointAgentEnv

    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm={algorithm!r}: expected one of {ALGORITHMS}")
    model = getattr(caid_algo, algorithm).load(model_path)
    env = JointAgentEnv(
        cmarl_envs.make(task, render_mode="rgb_array", max_cycles=max_cycles, render_context=render_context)
    )
    obs, _ = env.reset(seed=seed)
    frames, total, state, start = [env.render()], 0.0, None, np.ones(1, bool)
    done = False
    while not done:
        action, state = model.predict(obs, state=state, episode_start=start, deterministic=True)
        start = np.zeros(1, bool)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        frames.append(env.render())
        done = terminated or truncated
    env.close()
    return frames, total


def save_gif(frames: list[np.ndarray], path: Path, fps: float, colors: int = 64) -> None:
    """Write ``frames`` (``HxWx3`` uint8) as a looping GIF at ``fps`` frames per second.

    Every frame shares one palette of ``colors`` colours, taken from frames spread over the
    episode, without dithering: flat drawings stay exact and the file small (the GIF then
    stores only what changed from one frame to the next).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    sample = np.concatenate([frames[k] for k in np.linspace(0, len(frames) - 1, min(len(frames), 8)).astype(int)])
    palette = Image.fromarray(sample).quantize(colors, method=Image.Quantize.MEDIANCUT)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0, optimize=True)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description="Save one episode of a cmarl task as an animated GIF")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--task", default="balance", choices=cmarl_envs.list_envs())
    which.add_argument("--all", action="store_true", help=f"every physics task and one of each family: {ALL_TASKS}")
    p.add_argument("--policy", choices=("random", "zero"), default="random")
    p.add_argument("--model", default=None, help="a saved caid_algo model to roll out greedily instead of --policy")
    p.add_argument("--algorithm", choices=ALGORITHMS, default="CAID", help="the class of --model (default CAID)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-cycles", type=int, default=None, help="episode time limit (default: the task's)")
    p.add_argument("--fps", type=float, default=None, help="GIF frame rate (default: the env's render_fps)")
    p.add_argument("--render-context", action="store_true", help="caption frames with the episode's context")
    p.add_argument("--out", default=DEFAULT_OUT, help="output path; '{task}' is replaced (default outputs/{task}.gif)")
    args = p.parse_args(argv)
    if args.all and "{task}" not in args.out:
        p.error(f"--all writes one GIF per task: --out must contain '{{task}}', got {args.out!r}")
    if args.all and args.model:
        p.error("--model is trained on one task: give --task, not --all")
    if args.max_cycles is not None and args.max_cycles < 1:
        p.error(f"--max-cycles {args.max_cycles}: expected at least 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    tasks = ALL_TASKS if args.all else (args.task,)
    for task in tasks:
        if not cmarl_envs.is_available(task):
            print(f"{task}: skipped (its simulator does not import here)")
            continue
        if args.model:
            frames, total = model_frames(
                task, args.model, args.algorithm, args.seed, args.max_cycles, args.render_context
            )
            who = f"greedy {args.algorithm} from {args.model}"
        else:
            frames, total = rollout_frames(task, args.policy, args.seed, args.max_cycles, args.render_context)
            who = f"{args.policy} policy"
        fps = args.fps or task_module(task).task_class.render_fps
        out = Path(args.out.replace("{task}", task))
        save_gif(frames, out, fps)
        print(f"{task}: return {total:.3f} over {len(frames) - 1} steps ({who}) -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
