"""VDN: the sum of the agents' Q-values (Sunehag et al., 2018)."""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import nn


class VDNMixer(nn.Module):
    """``Q_tot = sum_i Q_i``; the state is ignored.

    :param n_agents: n (unused, for a common constructor).
    :param state_dim: d (unused).
    """

    #: the ``policy_kwargs`` keys this mixer reads: none, it has no parameters
    size_keys: ClassVar[tuple[str, ...]] = ()

    def __init__(self, n_agents: int, state_dim: int, **_: int) -> None:
        super().__init__()

    def forward(self, agent_qs: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """:param agent_qs: ``[B, T, n]``. :param state: ``[B, T, d]``. :return: ``[B, T, 1]``."""
        return agent_qs.sum(dim=-1, keepdim=True)
