"""The paper's Fig. 6 from one trained CAID model: t-SNE of raw states and of contextual states ``c_hat``.

Plays greedy episodes of the model's task on ``"train"`` contexts until ``--steps`` states are
collected, runs CAID's encoder (Eq. 2) and its decoder (greedy identities, the most likely
permutation) on each, and embeds the raw states and the ``c_hat`` in 2-D with scikit-learn's
t-SNE. Each point is coloured by the Lehmer code of the identity permutation the decoder
assigned (``n!`` codes). Beside the picture it measures what the picture is meant to show:

- *neighbour agreement*: the share of each point's 10 nearest neighbours in the 2-D embedding
  that got the same identity permutation (1 / n! when the permutation is unrelated to the layout);
- *identity follows body*: with ``permute_agents=True`` the env shuffles which body stands behind
  which agent name every episode; this is the share of steps whose body-to-identity assignment
  is the most common one (1 / n! when identities ignore the bodies, 1 when the decoder gives
  each body the same identity whatever its name), with the normalised mutual information
  between the two permutations (agent name to body, agent name to identity).

    python benchmarks/study_tsne.py --model ~/.cache/cmarl/study/balance__caid__s0/final.zip
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def lehmer_code(perm: np.ndarray) -> np.ndarray:
    """The rank in ``[0, n!)`` of each row of ``perm`` ``[N, n]`` (a permutation of ``0..n-1``), by Lehmer code."""
    n = perm.shape[1]
    code = np.zeros(len(perm), np.int64)
    for i in range(n):  # n is the team size (4 or 5): a loop over positions, vectorised over the rows
        smaller_after = (perm[:, i + 1 :] < perm[:, i : i + 1]).sum(1)
        code += smaller_after * math.factorial(n - 1 - i)
    return code


def collect(model, env_id: str, steps: int, seed: int, env_kwargs: dict) -> dict[str, np.ndarray]:
    """Greedy rollouts: raw states, agents' observations and each episode's agent-to-body map, per step."""
    import gymnasium

    import cmarl_envs  # noqa: F401

    env = gymnasium.make_vec(env_id, num_envs=8, context_distribution="train", **env_kwargs)
    obs, infos = env.reset(seed=seed)
    bodies = np.array([c["agent_to_entity"] for c in infos["context"]])
    out: dict[str, list[np.ndarray]] = {"state": [], "obs": [], "agent_to_entity": []}
    state, start, done = None, np.ones(env.num_envs, bool), np.zeros(env.num_envs, bool)
    while sum(len(s) for s in out["state"]) < steps:
        out["state"].append(obs["state"].copy())
        out["obs"].append(obs["obs"].copy())
        out["agent_to_entity"].append(bodies.copy())
        actions, state = model.predict(obs, state=state, episode_start=start, deterministic=True)
        # NEXT_STEP autoreset: after an episode's last step comes the reset step (its actions ignored), which
        # returns the new episode's first observation and context; that observation starts the recurrent state
        obs, _, term, trunc, infos = env.step(actions)
        start, done = done, term | trunc
        for b in np.flatnonzero(infos.get("_context", np.zeros(env.num_envs, bool))):
            bodies[b] = infos["context"][b]["agent_to_entity"]
    env.close()
    return {k: np.concatenate(v)[:steps] for k, v in out.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, required=True, help="a CAID model saved by the study (final.zip)")
    parser.add_argument("--env-id", default="cmarl_envs/Balance-v0")
    parser.add_argument("--steps", type=int, default=20_000, help="states to embed (the paper: 20,000)")
    parser.add_argument("--seed", type=int, default=30_000)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results_tsne.png")
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch
    from sklearn.manifold import TSNE
    from sklearn.metrics import normalized_mutual_info_score
    from sklearn.neighbors import NearestNeighbors

    from caid_algo import CAID

    model = CAID.load(str(args.model))
    data = collect(model, args.env_id, args.steps, args.seed, {"permute_agents": True})
    with torch.no_grad():
        memory, c_hat = model.online["encoder"](torch.as_tensor(data["state"]), torch.as_tensor(data["obs"]))
        ids, _ = model.online["decoder"](memory, sample=False)
    perm = ids.argmax(-1).numpy()  # [N, n]: agent name -> identity
    code = lehmer_code(perm)
    bodies = data["agent_to_entity"]  # [N, n]: agent name -> body
    body_identity = np.empty_like(perm)  # body -> the identity of the agent that drives it
    np.put_along_axis(body_identity, bodies, perm, axis=1)
    body_code = lehmer_code(body_identity)
    n = perm.shape[1]
    follows = float(np.bincount(body_code, minlength=math.factorial(n)).max() / len(body_code))
    nmi = float(normalized_mutual_info_score(lehmer_code(bodies), code))

    embeddings, agreement = {}, {}
    for name, x in (("contextual state c_hat", c_hat.numpy()), ("raw state s", data["state"])):
        emb = TSNE(n_components=2, init="pca", perplexity=30, random_state=0).fit_transform(x)
        _, idx = NearestNeighbors(n_neighbors=11).fit(emb).kneighbors(emb)
        agreement[name] = float((code[idx[:, 1:]] == code[:, None]).mean())
        embeddings[name] = emb
    fig, axes = plt.subplots(1, 2, figsize=(12, 6))
    fig.subplots_adjust(top=0.82, wspace=0.08)
    for ax, (name, emb) in zip(axes, embeddings.items()):
        sc = ax.scatter(emb[:, 0], emb[:, 1], c=code, cmap="hsv", vmin=0, vmax=math.factorial(n) - 1, s=2)
        ax.set_title(f"t-SNE of the {name}\nneighbour agreement {agreement[name]:.2f}")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.colorbar(sc, ax=axes, label="Lehmer code of the identity permutation")
    fig.suptitle(
        f"{args.env_id}: {len(code):,} states, {len(np.unique(code))} of {math.factorial(n)} permutations used"
    )
    fig.savefig(args.out, dpi=100)
    summary = {
        "model": str(args.model), "states": len(code), "permutations_used": int(len(np.unique(code))),
        "most_common_permutation_share": float(np.bincount(code).max() / len(code)),
        "neighbour_agreement": agreement, "chance_agreement": float(np.sum((np.bincount(code) / len(code)) ** 2)),
        "identity_follows_body": follows, "identity_follows_body_chance": 1 / math.factorial(n),
        "nmi_agent_to_body_vs_agent_to_identity": nmi,
    }  # fmt: skip
    args.out.with_suffix(".json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
