"""The contextual state encoder (CAID, Section 4.1, Eq. 2)."""

from __future__ import annotations

import torch
from torch import nn


class ContextualStateEncoder(nn.Module):
    """A Transformer encoder over the n + 1 tokens ``[s, z^1, ..., z^n]``: ``c_hat = f^Encoder(s, z)`` (Eq. 2).

    The state and each observation are projected to ``d_model``; there is no positional
    encoding over agents, so the encoding of each agent does not depend on its index.

    :param state_dim: d.
    :param obs_dim: observation width.
    :param d_model: token width.
    :param n_heads: attention heads.
    :param n_layers: encoder layers.
    """

    def __init__(self, state_dim: int, obs_dim: int, d_model: int, n_heads: int, n_layers: int) -> None:
        super().__init__()
        self.state_proj = nn.Linear(state_dim, d_model)
        self.obs_proj = nn.Linear(obs_dim, d_model)
        layer = nn.TransformerEncoderLayer(d_model, n_heads, 2 * d_model, dropout=0.0, batch_first=True)
        self.encoder = nn.TransformerEncoder(layer, n_layers, enable_nested_tensor=False)

    def forward(self, state: torch.Tensor, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:param state: ``[N, d]``. :param obs: ``[N, n, obs_dim]``.

        :return: the encoded tokens ``[N, n + 1, d_model]`` (the decoder's memory) and ``c_hat`` ``[N, d_model]``,
            the state token's encoding.
        """
        tokens = torch.cat([self.state_proj(state).unsqueeze(1), self.obs_proj(obs)], dim=1)  # [N, n + 1, D]
        memory = self.encoder(tokens)  # [N, n + 1, D]
        return memory, memory[:, 0]
