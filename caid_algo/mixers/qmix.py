"""QMIX: a monotonic mixing network whose weights come from hypernetworks over the state (Rashid et al., 2018)."""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import nn

from caid_algo.common.defaults import TABLE2


class QMixer(nn.Module):
    """PyMARL2's ``nmix``: ``Q_tot = ELU(q |W1(s)| + b1(s)) |w2(s)| + b2(s)``, monotonic in every ``Q_i``.

    :param n_agents: n.
    :param state_dim: d.
    :param mixing_embed_dim: hidden width of the mixer.
    :param hypernet_embed: hidden width of the weight hypernetworks.
    """

    #: the ``policy_kwargs`` keys this mixer reads
    size_keys: ClassVar[tuple[str, ...]] = ("mixing_embed_dim", "hypernet_embed")

    def __init__(
        self,
        n_agents: int,
        state_dim: int,
        mixing_embed_dim: int = TABLE2.mixing_embed_dim,
        hypernet_embed: int = TABLE2.hypernet_embed,
    ) -> None:
        super().__init__()
        self.n_agents, self.embed = n_agents, mixing_embed_dim
        self.hyper_w1 = nn.Sequential(
            nn.Linear(state_dim, hypernet_embed), nn.ReLU(), nn.Linear(hypernet_embed, n_agents * mixing_embed_dim)
        )
        self.hyper_b1 = nn.Linear(state_dim, mixing_embed_dim)
        self.hyper_w2 = nn.Sequential(
            nn.Linear(state_dim, hypernet_embed), nn.ReLU(), nn.Linear(hypernet_embed, mixing_embed_dim)
        )
        self.hyper_b2 = nn.Sequential(nn.Linear(state_dim, mixing_embed_dim), nn.ReLU(), nn.Linear(mixing_embed_dim, 1))

    def forward(self, agent_qs: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """:param agent_qs: ``[B, T, n]``. :param state: ``[B, T, d]``. :return: ``[B, T, 1]``."""
        b, t, n = agent_qs.shape
        qs = agent_qs.reshape(b * t, 1, n)  # [B*T, 1, n]
        s = state.reshape(b * t, -1)  # [B*T, d]
        w1 = self.hyper_w1(s).abs().reshape(b * t, n, self.embed)  # [B*T, n, E]
        b1 = self.hyper_b1(s).reshape(b * t, 1, self.embed)  # [B*T, 1, E]
        hidden = nn.functional.elu(torch.bmm(qs, w1) + b1)  # [B*T, 1, E]
        w2 = self.hyper_w2(s).abs().reshape(b * t, self.embed, 1)  # [B*T, E, 1]
        b2 = self.hyper_b2(s).reshape(b * t, 1, 1)  # [B*T, 1, 1]
        return (torch.bmm(hidden, w2) + b2).reshape(b, t, 1)  # [B, T, 1]
