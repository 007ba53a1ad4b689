"""The agent identity decoder (CAID, Section 4.2, Eqs. 3-5 and 8)."""

from __future__ import annotations

import torch
from torch import nn

from caid_algo.caid.attention import attention, project_t


def _draw(p: torch.Tensor) -> torch.Tensor:
    """One index per row of ``p`` ``[N, n]``, drawn with probability ``p`` (rows sum to 1; zeros are never drawn).

    By the inverse CDF from one uniform per row: the first index whose cumulative sum reaches
    ``u * total``, ``u`` in (0, 1]. The same law as ``torch.multinomial(p, 1)`` at a fraction of
    its cost (which draws an exponential per entry).

    :return: ``[N, 1]`` long.
    """
    cdf = p.cumsum(-1)  # [N, n]
    threshold = (1.0 - torch.rand(p.shape[0], 1, device=p.device, dtype=p.dtype)) * cdf[:, -1:]  # (0, total]
    return (cdf < threshold).sum(-1, keepdim=True)


class _CausalDecoderLayer(nn.Module):
    """A post-norm Transformer decoder layer run one position at a time.

    Under a causal mask a position's output depends only on the positions before it, so the
    layer caches the keys and values of earlier positions (and of the memory) and computes
    only the new position: the same values as ``nn.TransformerDecoderLayer`` with a causal
    ``tgt_mask``, at n instead of n(n+1)/2 tokens.
    """

    def __init__(self, d_model: int, n_heads: int) -> None:
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d_model, n_heads, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(d_model, n_heads, batch_first=True)
        self.ff = nn.Sequential(nn.Linear(d_model, 2 * d_model), nn.ReLU(), nn.Linear(2 * d_model, d_model))
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(d_model), nn.LayerNorm(d_model), nn.LayerNorm(d_model)

    def forward(self, x: torch.Tensor, cache: dict[str, torch.Tensor], memory: torch.Tensor) -> torch.Tensor:
        """:param x: the new position ``[N, 1, D]``. :param cache: this layer's keys and values (updated).
        :param memory: ``[N, M, D]``. :return: the new position's output ``[N, 1, D]``.
        """
        n, _, d = x.shape
        sa, ca = self.self_attn, self.cross_attn
        x = x.reshape(n, d)
        if not cache:  # the first position: its own key and value only, and the memory's (kept for later positions)
            m = memory.shape[1]
            tokens = memory.transpose(0, 1).reshape(m * n, d)  # token-major (free for the encoder's output)
            kv = project_t(tokens, ca.in_proj_weight[d:], ca.in_proj_bias[d:]).view(2, d, m, n)
            cache["mem_k"], cache["mem_v"] = kv.unbind(0)  # [D, M, N] each
            kv = project_t(x, sa.in_proj_weight[d:], sa.in_proj_bias[d:]).view(2, d, 1, n)
            cache["k"], cache["v"] = kv.unbind(0)  # [D, 1, N] each
            # one position: the softmax is exactly 1, the output exactly its value
            att = cache["v"].reshape(d, n).T
        else:  # query, key and value of the new position in one product
            q, k, v = project_t(x, sa.in_proj_weight, sa.in_proj_bias).view(3, d, 1, n).unbind(0)  # [D, 1, N]
            cache["k"] = torch.cat([cache["k"], k], dim=1)  # [D, a + 1, N]
            cache["v"] = torch.cat([cache["v"], v], dim=1)
            att = attention(q, cache["k"], cache["v"], sa.num_heads).reshape(n, d)
        x = self.norm1(x + sa.out_proj(att))
        q = project_t(x, ca.in_proj_weight[:d], ca.in_proj_bias[:d]).view(d, 1, n)
        x = self.norm2(x + ca.out_proj(attention(q, cache["mem_k"], cache["mem_v"], ca.num_heads).reshape(n, d)))
        return self.norm3(x + self.ff(x)).unsqueeze(1)


class AgentIdentityDecoder(nn.Module):
    """A causal Transformer decoder that assigns the n identities agent by agent.

    Step ``a`` reads the tokens ``[BOS, id^1, ..., id^{a-1}]`` (each added to the encoding of
    the agent it is decoded for) and attends to the encoder's memory; its logits over the n
    identities are masked where an identity is taken (Eq. 4, the mask M), so the result is
    always a permutation; the identity is drawn (Eq. 5) or taken greedily, and passed on as a
    straight-through one-hot ``id = onehot + P - StopGrad(P)`` (Eq. 8).

    :param n_agents: n (also the number of identities).
    :param d_model: token width.
    :param n_heads: attention heads.
    :param n_layers: decoder layers.
    """

    def __init__(self, n_agents: int, d_model: int, n_heads: int, n_layers: int) -> None:
        super().__init__()
        self.n_agents = n_agents
        self.bos = nn.Parameter(torch.randn(d_model) * 0.02)
        self.id_embed = nn.Linear(n_agents, d_model, bias=False)
        self.layers = nn.ModuleList(_CausalDecoderLayer(d_model, n_heads) for _ in range(n_layers))
        self.head = nn.Linear(d_model, n_agents)

    def forward(self, memory: torch.Tensor, sample: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        """:param memory: the encoder's tokens ``[N, n + 1, D]`` (state first, then the agents).
        :param sample: draw identities (Eq. 5); False takes the most likely free identity.
        :return: straight-through one-hot identities ``[N, n, n]`` (agent, identity) and their
            probabilities ``identity_probs`` ``[N, n, n]``.
        """
        n_seq, n = memory.shape[0], self.n_agents
        taken = torch.zeros(n_seq, n, dtype=torch.bool, device=memory.device)
        caches: list[dict[str, torch.Tensor]] = [{} for _ in self.layers]
        previous = self.bos.expand(n_seq, -1)  # [N, D]: BOS, then the embedding of the last identity
        identities, probs = [], []
        agent_tokens = memory[:, 1:].unbind(1)  # n x [N, D] (one backward op rather than one per agent)
        for a in range(n - 1):
            h = (previous + agent_tokens[a]).unsqueeze(1)  # [N, 1, D]
            for layer, cache in zip(self.layers, caches):
                h = layer(h, cache, memory)
            # Eqs. 3-4: softmax over the identities still free
            p = torch.softmax(self.head(h[:, 0]).masked_fill(taken, -torch.inf), dim=-1)  # [N, n]
            # Eq. 5: draw (or take greedily) an identity
            idx = _draw(p.detach()) if sample else p.detach().argmax(-1, keepdim=True)  # [N, 1]
            hard = torch.zeros_like(p).scatter_(-1, idx, 1.0)  # [N, n]
            # Eq. 8: straight-through one-hot
            identity = hard + p - p.detach()
            taken = taken | hard.bool()
            identities.append(identity)
            probs.append(p)
            if a < n - 2:
                previous = self.id_embed(identity)
        # the last agent gets the one identity left: its masked softmax is exactly that one-hot, with zero
        # gradient, so its decoding step is skipped (same values and gradients, n - 1 decoding steps)
        last = (~taken).float()  # [N, n]
        identities.append(last)
        probs.append(last)
        return torch.stack(identities, dim=1), torch.stack(probs, dim=1)  # [N, n, n] each
