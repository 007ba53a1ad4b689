"""The contextual state encoder (CAID, Section 4.1, Eq. 2)."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


def encoder_layer_forward(layer: nn.TransformerEncoderLayer, x: torch.Tensor) -> torch.Tensor:
    """``layer(x)`` for a post-norm, ReLU, dropout-free, batch-first layer, without ``nn.MultiheadAttention``'s copies.

    The packed query/key/value projection is one product, split by views into the
    ``[N, h, L, dh]`` layout that ``scaled_dot_product_attention`` reads (the module's own
    path transposes to sequence-first, packs ``[3, L, N, D]`` and copies, forward and
    backward). The attention kernel, the projections and the norms are the module's, so the
    values are the same (tested to 0 difference on CPU).

    :param x: ``[N, L, D]``. :return: ``[N, L, D]``.
    """
    sa = layer.self_attn
    n, length, d = x.shape
    h = sa.num_heads
    qkv = F.linear(x, sa.in_proj_weight, sa.in_proj_bias)  # [N, L, 3D]
    q, k, v = qkv.view(n, length, 3, h, d // h).permute(2, 0, 3, 1, 4).unbind(0)  # [N, h, L, dh] each
    att = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(n, length, d)  # [N, L, D]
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
        memory = torch.cat([self.state_proj(state).unsqueeze(1), self.obs_proj(obs)], dim=1)  # [N, n + 1, D]
        for layer in self.encoder.layers:
            memory = encoder_layer_forward(layer, memory)  # [N, n + 1, D]
        return memory, memory[:, 0]
