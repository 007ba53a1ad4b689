"""The action regulator (CAID, Section 4.3, Eq. 6)."""

from __future__ import annotations

import torch
from torch import nn


class ActionRegulator(nn.Module):
    """``Q_hat_a = |w(id^a)| Q_a + b(id^a)`` with one scalar w and b per agent (Eq. 6).

    Two linear layers map the one-hot identity to w and b. A positive scale and a shared
    bias over the agent's actions leave its greedy action unchanged, so IGM holds and
    execution needs only the raw agent Q-values.

    The paper does not say how w and b start. ``init="unit"`` starts every identity at
    ``|w| = 1, b = 0``, so CAID's first updates are QMIX's; ``init="default"`` keeps PyTorch's
    uniform init, under which ``|w|`` of different identities can differ several-fold at step 0.
    ``docs/algorithm.md`` ("The pilot") gives the measurements behind the default.

    :param n_agents: n (the identity width).
    :param init: ``"unit"`` or ``"default"``.
    """

    INITS = ("unit", "default")

    def __init__(self, n_agents: int, init: str = "unit") -> None:
        super().__init__()
        if init not in self.INITS:
            raise ValueError(f"regulator init must be one of {list(self.INITS)}, got {init!r}")
        self.w = nn.Linear(n_agents, 1)
        self.b = nn.Linear(n_agents, 1)
        if init == "unit":
            with torch.no_grad():
                for layer, bias in ((self.w, 1.0), (self.b, 0.0)):
                    layer.weight.zero_()
                    layer.bias.fill_(bias)

    def forward(self, agent_qs: torch.Tensor, identities: torch.Tensor) -> torch.Tensor:
        """:param agent_qs: ``[..., n, A]``. :param identities: ``[..., n, n]`` one-hot rows.

        :return: regulated Q-values ``[..., n, A]``.
        """
        return self.w(identities).abs() * agent_qs + self.b(identities)  # [..., n, 1] broadcast over A
