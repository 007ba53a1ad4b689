"""The action regulator (CAID, Section 4.3, Eq. 6)."""

from __future__ import annotations

import torch
from torch import nn


class ActionRegulator(nn.Module):
    """``Q_hat_a = |w(id^a)| Q_a + b(id^a)`` with one scalar w and b per agent (Eq. 6).

    Two linear layers map the one-hot identity to w and b. A positive scale and a shared
    bias over the agent's actions leave its greedy action unchanged, so IGM holds and
    execution needs only the raw agent Q-values.

    :param n_agents: n (the identity width).
    """

    def __init__(self, n_agents: int) -> None:
        super().__init__()
        self.w = nn.Linear(n_agents, 1)
        self.b = nn.Linear(n_agents, 1)

    def forward(self, agent_qs: torch.Tensor, identities: torch.Tensor) -> torch.Tensor:
        """:param agent_qs: ``[..., n, A]``. :param identities: ``[..., n, n]`` one-hot rows.

        :return: regulated Q-values ``[..., n, A]``.
        """
        return self.w(identities).abs() * agent_qs + self.b(identities)  # [..., n, 1] broadcast over A
