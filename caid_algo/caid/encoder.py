"""The contextual state encoder (CAID, Section 4.1, Eq. 2)."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from caid_algo.caid.attention import attention, project_t


def encoder_layer_forward(layer: nn.TransformerEncoderLayer, x: torch.Tensor) -> torch.Tensor:
    """``layer(x)`` for a post-norm, ReLU, dropout-free layer, on token-major input, with CAID's attention.

    The packed query/key/value projection is one product that lands in the feature-major
    layout :func:`~caid_algo.caid.attention.attention` reads; the projections and norms are the
    module's, so the values are those of ``layer`` on the batch-first tokens (tested).

    :param x: ``[L, N, D]`` (token, sequence, channel). :return: ``[L, N, D]``.
    """
    sa = layer.self_attn
    length, n, d = x.shape
    qkv = project_t(x.reshape(length * n, d), sa.in_proj_weight, sa.in_proj_bias).view(3, d, length, n)
    att = attention(*qkv.unbind(0), sa.num_heads)  # [L, N, D]
    x = layer.norm1(x + sa.out_proj(att))
    return layer.norm2(x + layer.linear2(F.relu(layer.linear1(x))))


class ContextualStateEncoder(nn.Module):
    """A Transformer encoder over the n + 1 tokens ``[s, z^1, ..., z^n]``: ``c_hat = f^Encoder(s, z)`` (Eq. 2).

    The state and each observation are projected to ``d_model``; there is no positional
    encoding over agents, so the encoding of each agent does not depend on its index. The
    layers are ``nn.TransformerEncoderLayer`` s (post-norm, ReLU, no dropout), run by
    :func:`encoder_layer_forward`.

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

        :return: the encoded tokens ``[N, n + 1, D]`` (the decoder's memory) and ``c_hat`` ``[N, D]``,
            the state token's encoding.
        """
        # token-major [n + 1, N, D], so that each token's rows are contiguous for the attention's layout
        tokens = torch.cat([self.state_proj(state).unsqueeze(0), self.obs_proj(obs.transpose(0, 1))], dim=0)
        for layer in self.encoder.layers:
            tokens = encoder_layer_forward(layer, tokens)
        return tokens.transpose(0, 1), tokens[0]  # [N, n + 1, D] (a view), [N, D]
