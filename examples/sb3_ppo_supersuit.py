"""PPO with parameter sharing on a cmarl task: PettingZoo's own SB3 recipe.

The baseline a researcher reaches for first (PettingZoo's SB3 tutorials,
``tutorials/SB3/*/sb3_*_vector.py``): SuperSuit turns the ParallelEnv into a vector env in
which **each agent is one SB3 env slot**, copies it ``n`` times, and one ``PPO("MlpPolicy")``
is trained on every agent's experience, so the agents share one policy. SB3's
``total_timesteps`` therefore counts agent-steps (``n_agents`` per env-step), and
``VecMonitor`` logs one episode per agent slot, each with the team return (every agent
receives the team reward).

One step the tutorial lacks, marked below (``# cmarl:``): SB3's
``PPO(seed=...)`` calls ``env.seed``, which SuperSuit's Gymnasium-1.x vector env lacks
(``AttributeError: 'ConcatVecEnv' object has no attribute 'seed'``). The example seeds SB3
with ``set_random_seed`` and the envs through one seeded reset, which gives copy ``i`` the
seed ``seed + i``. That reset matters: ``concat_vec_envs_v1`` makes its copies by a
``cloudpickle`` round trip of one env, so unseeded copies would share its random
generator state and draw the same contexts.

SB3's ``MlpPolicy`` samples without action masks, so the envs are built with
``masked_actions="noop"`` (the default of ``--masked-actions`` here): on the masked families
(skirmish, traffic) a masked action is replaced by the agent's first legal action and
counted in ``infos[agent]["masked_action_replaced"]``; physics tasks mask nothing.
``VecMonitor``'s ``episode`` statistics sit beside ours (``cmarl_episode_<stat>``).

Usage::

    python examples/sb3_ppo_supersuit.py --task balance --timesteps 200000
    python examples/sb3_ppo_supersuit.py --task dispersion --continuous
    python examples/sb3_ppo_supersuit.py --task protoss_5_vs_5 --timesteps 100000
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import supersuit as ss
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecMonitor

import cmarl_envs

Policy = Callable[[np.ndarray], np.ndarray]  # [n_agents, obs_dim] -> [n_agents] (or [n_agents, 2])


def make_vec_env(task: str, n_envs: int, seed: int, *, num_cpus: int = 0, **env_kwargs: Any) -> VecMonitor:
    """``n_envs`` copies of ``task`` as one SB3 vector env of ``n_envs * n_agents`` agent slots.

    :param task: the task (any family).
    :param n_envs: episodes stepped side by side.
    :param seed: copy ``i`` is reset with ``seed + i``.
    :param num_cpus: SuperSuit worker processes (0: all in this process). With more than
        one, SuperSuit gives process ``p`` seed ``seed + p`` and its env ``j`` ``seed + p + j``,
        so seeds overlap across processes.
    :param env_kwargs: arguments of the env (``continuous_actions``, ``max_cycles``,
        ``masked_actions``, ...); ``masked_actions`` defaults to ``"noop"`` here.
    :return: the vector env, wrapped in ``VecMonitor``.
    """
    env = cmarl_envs.make(task, **{"masked_actions": "noop", **env_kwargs})
    venv = ss.pettingzoo_env_to_vec_env_v1(env)  # one vector slot per agent
    venv = ss.concat_vec_envs_v1(venv, n_envs, num_cpus=num_cpus, base_class="stable_baselines3")
    venv.venv.reset(seed=seed)  # cmarl: copy i gets seed + i; SB3's own seed path stops at SuperSuit
    with warnings.catch_warnings():  # supersuit's SB3 wrapper does not forward render_mode
        warnings.filterwarnings("ignore", message="The `render_mode` attribute is not defined")
        return VecMonitor(venv)


def build_model(venv: VecMonitor, seed: int, **ppo_kwargs: Any) -> PPO:
    """``PPO("MlpPolicy")`` with the rollout sizes used here (overridable), seeded.

    :param venv: from :func:`make_vec_env`.
    :param seed: seeds Python, NumPy and torch before the networks are built.
    :param ppo_kwargs: any PPO argument.
    """
    set_random_seed(seed)  # not PPO(seed=...): that calls venv.seed, which supersuit lacks
    settings: dict[str, Any] = {"n_steps": 128, "batch_size": 256, "n_epochs": 10, "gamma": 0.99, "verbose": 0}
    settings.update(ppo_kwargs)
    return PPO("MlpPolicy", venv, **settings)


def evaluate(task: str, policy: Policy | None, episodes: int, seed: int, **env_kwargs: Any) -> list[float]:
    """Team returns of ``episodes`` episodes on the plain ParallelEnv (seeds ``seed``, ``seed + 1``, ...).

    :param policy: maps the stacked observations to one action per agent; ``None`` samples
        each agent's action space (seeded).
    """
    env = cmarl_envs.make(task, **{"masked_actions": "noop", **env_kwargs})
    returns = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        for i, a in enumerate(env.possible_agents):
            env.action_space(a).seed(seed + 7919 * k + i)
        total = 0.0
        while env.agents:
            if policy is None:
                actions = {a: env.action_space(a).sample() for a in env.agents}
            else:
                chosen = policy(np.stack([obs[a] for a in env.possible_agents]))
                actions = {a: chosen[i] for i, a in enumerate(env.possible_agents) if a in env.agents}
            obs, rewards, _, _, _ = env.step(actions)
            total += float(next(iter(rewards.values())))
        returns.append(total)
    env.close()
    return returns


def model_policy(model: PPO) -> Policy:
    """The trained policy, deterministic, as a :data:`Policy`."""

    def act(obs: np.ndarray) -> np.ndarray:
        action, _ = model.predict(obs, deterministic=True)
        return action if model.action_space.shape else action.astype(np.int64)

    return act


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description="PPO with parameter sharing (SuperSuit + SB3) on a cmarl task")
    p.add_argument("--task", default="balance", choices=cmarl_envs.list_envs())
    p.add_argument("--timesteps", type=int, default=200_000, help="agent-steps of training (default 200000)")
    p.add_argument("--n-envs", type=int, default=8, help="env copies (default 8)")
    p.add_argument("--num-cpus", type=int, default=0, help="SuperSuit worker processes (default 0: in process)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--continuous", action="store_true", help="physics: Box(-1, 1, (2,)) actions, not Discrete(9)")
    p.add_argument(
        "--masked-actions",
        default="noop",
        choices=["noop", "raise"],
        help="what a masked action does (default noop: the first legal action; raise: an error)",
    )
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--out", type=Path, default=None, help="where to save the model (default outputs/ppo_<task>.zip)")
    args = p.parse_args(argv)
    if args.timesteps < 1 or args.n_envs < 1 or args.eval_episodes < 1:
        p.error("--timesteps, --n-envs and --eval-episodes must be positive")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    env_kwargs: dict[str, Any] = {"masked_actions": args.masked_actions}
    if args.continuous:
        env_kwargs["continuous_actions"] = True
    venv = make_vec_env(args.task, args.n_envs, args.seed, num_cpus=args.num_cpus, **env_kwargs)
    model = build_model(venv, args.seed, verbose=1)
    start = time.perf_counter()
    model.learn(total_timesteps=args.timesteps)
    minutes = (time.perf_counter() - start) / 60
    out = args.out or Path("outputs") / f"ppo_{args.task}.zip"
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    venv.close()

    eval_seed = args.seed + 10_000  # episodes the training never saw
    trained = evaluate(args.task, model_policy(model), args.eval_episodes, eval_seed, **env_kwargs)
    random = evaluate(args.task, None, args.eval_episodes, eval_seed, **env_kwargs)
    print(f"task {args.task}: {args.timesteps} agent-steps in {minutes:.1f} min; model saved to {out}")
    print(f"  PPO (deterministic): mean return {np.mean(trained):8.3f} +- {np.std(trained):.3f} over {len(trained)}")
    print(f"  random policy:       mean return {np.mean(random):8.3f} +- {np.std(random):.3f} over {len(random)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
