"""What a trained value-decomposition model's Q-values say about its greedy policy (the passage failure).

For one saved QMIX or VDN model (mixers that read the agents' utilities and the state; QPLEX's also
reads the actions and is not covered), plays greedy episodes on ``"train"`` contexts and reports, per
episode and over all of them:

- how state-dependent the greedy policy is: the share of agent-steps taking each agent's most
  common action (1.0: a fixed action whatever the observation), and the action most agent-steps
  take with its share;
- the agents' utilities ``Q_i``: their range, and their spread over the actions at a step (max - min);
- the mixer's ``Q_tot`` of the greedy joint action against the realised discounted return from
  that step (``gamma`` of the model), at the first, middle and last steps and as a mean ratio.

    python benchmarks/study_q_values.py --model ~/.cache/cmarl/study/passage__qmix__s2/final.zip \
        --env-id cmarl_envs/Passage-v0 --episodes 5

It reads the model with the library's own ``load`` (no pickle) and trains nothing.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium
import numpy as np
import torch

import caid_algo
import cmarl_envs  # noqa: F401  (registers the ids)


def greedy_episode(model: caid_algo.QMIX | caid_algo.VDN, env: gymnasium.Env, seed: int) -> dict[str, np.ndarray]:
    """One greedy episode: agent utilities ``[T, n, A]``, greedy actions ``[T, n]``, ``Q_tot`` and rewards ``[T]``."""
    obs, _ = env.reset(seed=seed)
    n = obs["obs"].shape[0]
    hidden = model.agent.init_hidden(1, n)
    last = torch.full((1, n), -1, dtype=torch.long)
    utilities, actions, q_tot, rewards = [], [], [], []
    with torch.no_grad():
        while True:
            o = torch.as_tensor(obs["obs"][None], dtype=torch.float32)
            q, hidden = model.agent(model._agent_inputs(o, last, model.online), hidden)
            q = q.masked_fill(torch.as_tensor(obs["action_mask"][None] == 0), -torch.inf)
            a = q.argmax(-1)  # [1, n]
            chosen = q.gather(-1, a[..., None])[..., 0]
            s = torch.as_tensor(obs["state"][None, None], dtype=torch.float32)
            q_tot.append(float(model.online["mixer"](chosen[:, None], s).reshape(-1)[0]))
            utilities.append(q[0].numpy().copy())
            actions.append(a[0].numpy().copy())
            obs, r, terminated, truncated, _ = env.step(a[0].numpy())
            rewards.append(float(np.sum(r)))
            last = a
            if terminated or truncated:
                return {"utilities": np.array(utilities), "actions": np.array(actions),
                        "q_tot": np.array(q_tot), "rewards": np.array(rewards)}  # fmt: skip


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    out, acc = np.zeros_like(rewards), 0.0
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + gamma * acc
        out[t] = acc
    return out


def summarise(ep: dict[str, np.ndarray], gamma: float) -> dict[str, float]:
    acts, u = ep["actions"], ep["utilities"]
    finite = np.where(np.isfinite(u), u, np.nan)
    top_share = np.mean([np.unique(acts[:, i], return_counts=True)[1].max() / len(acts) for i in range(acts.shape[1])])
    values, counts = np.unique(acts, return_counts=True)
    g = discounted_returns(ep["rewards"], gamma)
    mid = len(g) // 2
    return {
        "steps": len(acts),
        "return": float(ep["rewards"].sum()),
        "reward_per_step": float(ep["rewards"].mean()),
        "most_common_action_share": float(top_share),
        "modal_action": int(values[counts.argmax()]),
        "modal_action_share": float(counts.max() / acts.size),
        "utility_min": float(np.nanmin(finite)),
        "utility_max": float(np.nanmax(finite)),
        "utility_spread_over_actions": float(np.nanmean(np.nanmax(finite, -1) - np.nanmin(finite, -1))),
        "q_tot_first": float(ep["q_tot"][0]),
        "return_first": float(g[0]),
        "q_tot_mid": float(ep["q_tot"][mid]),
        "return_mid": float(g[mid]),
        "q_tot_over_return": float(np.mean(ep["q_tot"][: mid + 1]) / np.mean(g[: mid + 1])),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, required=True)
    p.add_argument("--algo", default="QMIX", choices=["QMIX", "VDN"])
    p.add_argument("--env-id", default="cmarl_envs/Passage-v0")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--out", type=Path, help="write the per-episode summaries here as JSON")
    args = p.parse_args()
    torch.set_num_threads(1)
    model = getattr(caid_algo, args.algo).load(args.model)
    env = gymnasium.make(args.env_id, permute_agents=True, context_distribution="train")
    rows = [summarise(greedy_episode(model, env, args.seed + i), model.hparams["gamma"]) for i in range(args.episodes)]
    mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k != "modal_action"}  # an id, not a number
    for k, v in mean.items():
        print(f"{k:30s} {v:12.3f}")
    print(f"{'modal_action per episode':30s} {[r['modal_action'] for r in rows]}")
    if args.out:
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(json.dumps({"model": str(args.model), "episodes": rows, "mean": mean}, indent=1))
        tmp.replace(args.out)


if __name__ == "__main__":
    main()
