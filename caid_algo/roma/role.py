"""ROMA's role networks: the role encoder, the trajectory-conditioned posterior and the dissimilarity model.

Wang, Dong, Lesser and Zhang, "ROMA: Multi-Agent Reinforcement Learning with Emergent Roles",
ICML 2020 (arxiv.org/abs/2003.08039). Sizes and the variance floor follow the authors'
``latent_ce_dis_rnn_agent`` (github.com/TonghanWang/ROMA): each network is
``Linear -> norm -> LeakyReLU -> Linear`` of width ``NN_HIDDEN_SIZE``. The authors' norm is
``BatchNorm1d``, which normalises over the batch: at acting time that batch is the agents of a
step, so an agent's role would read the others' inputs (and one agent alone has no batch
statistics). Here it is ``LayerNorm``, per input, which keeps each role decentralised.
"""

from __future__ import annotations

import torch
from torch import nn


def role_mlp(input_dim: int, hidden_dim: int, output_dim: int) -> nn.Sequential:
    """``Linear(in, H) -> LayerNorm(H) -> LeakyReLU -> Linear(H, out)`` (the authors' shape, see the module doc)."""
    return nn.Sequential(
        nn.Linear(input_dim, hidden_dim), nn.LayerNorm(hidden_dim), nn.LeakyReLU(), nn.Linear(hidden_dim, output_dim)
    )


class DiagonalGaussian(nn.Module):
    """An MLP to a diagonal Gaussian: ``mean`` and ``var = max(exp(raw), var_floor)`` of width ``latent_dim``.

    As the authors: the second half of the output is a log-variance, exponentiated and floored
    (``th.clamp(th.exp(.), min=var_floor)``), so no role is ever deterministic.

    :param input_dim: width of the input.
    :param latent_dim: width of the role embedding.
    :param hidden_dim: the MLP's width (the authors' ``NN_HIDDEN_SIZE``).
    :param var_floor: the least variance (the authors' ``var_floor``).
    """

    def __init__(self, input_dim: int, latent_dim: int, hidden_dim: int, var_floor: float) -> None:
        super().__init__()
        self.latent_dim, self.var_floor = latent_dim, var_floor
        self.net = role_mlp(input_dim, hidden_dim, 2 * latent_dim)

    def forward(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:param inputs: ``[..., input_dim]``. :return: ``mean`` and ``var``, each ``[..., latent_dim]``."""
        out = self.net(inputs)
        mean, log_var = out[..., : self.latent_dim], out[..., self.latent_dim :]
        return mean, log_var.exp().clamp(min=self.var_floor)


class RoleNetworks(nn.Module):
    """The role encoder ``p(rho | o)``, the posterior ``q_xi(rho | tau, o)`` and the dissimilarity model ``d_phi``.

    - ``encoder``: each agent's input (observation, last action, agent index: the authors' whole
      agent input) to its role distribution; the only part used at execution.
    - ``posterior``: ``[h, input]`` (``h`` the agent's GRU state before the step, its trajectory) to
      a Gaussian over roles, the variational bound of the identifiability term.
    - ``dissimilarity``: ``|d_phi([rho_i, rho_j])|``, a scalar per ordered pair of roles.

    :param input_dim: width of an agent's input.
    :param rnn_hidden_dim: width of the agent's GRU state.
    :param latent_dim: width of the role embedding (authors: 3).
    :param hidden_dim: the networks' width (authors' ``NN_HIDDEN_SIZE``: 16).
    :param var_floor: the least variance of both Gaussians (authors: 0.002).
    """

    def __init__(self, input_dim: int, rnn_hidden_dim: int, latent_dim: int, hidden_dim: int, var_floor: float) -> None:
        super().__init__()
        self.latent_dim = latent_dim
        self.encoder = DiagonalGaussian(input_dim, latent_dim, hidden_dim, var_floor)
        self.posterior = DiagonalGaussian(rnn_hidden_dim + input_dim, latent_dim, hidden_dim, var_floor)
        self.dissimilarity = role_mlp(2 * latent_dim, hidden_dim, 1)

    def roles(self, inputs: torch.Tensor, sample: bool = True) -> torch.Tensor:
        """Each agent's role from its own input: a reparameterised sample (or the mean).

        :param inputs: ``[..., input_dim]``. :param sample: draw ``mean + sqrt(var) * eps`` (torch's generator);
            False: the mean.
        :return: ``[..., latent_dim]``.
        """
        mean, var = self.encoder(inputs)
        return mean + var.sqrt() * torch.randn_like(mean) if sample else mean

    def pair_dissimilarity(self, roles: torch.Tensor) -> torch.Tensor:
        """``|d_phi([rho_i, rho_j])|`` for every ordered pair of agents.

        :param roles: ``[..., n, latent_dim]``. :return: ``[..., n, n]`` (``[i, j]``: agent i with agent j).
        """
        n = roles.shape[-2]
        left = roles.unsqueeze(-2).expand(*roles.shape[:-1], n, self.latent_dim)  # [..., n(i), n(j), L]
        right = roles.unsqueeze(-3).expand_as(left)
        return self.dissimilarity(torch.cat([left, right], dim=-1)).squeeze(-1).abs()
