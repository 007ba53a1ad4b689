"""The shared-parameter recurrent agent network (PyMARL2's ``n_rnn_agent``)."""

from __future__ import annotations

import torch
from torch import nn


class RNNAgent(nn.Module):
    """Linear -> ReLU -> GRUCell -> Linear, shared by all agents.

    :param input_dim: agent input width (observation, last action, optional one-hot index).
    :param n_actions: number of discrete actions.
    :param hidden_dim: GRU width.
    """

    def __init__(self, input_dim: int, n_actions: int, hidden_dim: int) -> None:
        super().__init__()
        self.hidden_dim = hidden_dim
        self.fc1 = nn.Linear(input_dim, hidden_dim)
        self.rnn = nn.GRUCell(hidden_dim, hidden_dim)
        self.fc2 = nn.Linear(hidden_dim, n_actions)

    def init_hidden(self, batch: int, n_agents: int) -> torch.Tensor:
        """:return: zeros ``[batch, n_agents, hidden_dim]``."""
        return self.fc1.weight.new_zeros(batch, n_agents, self.hidden_dim)

    def forward(self, inputs: torch.Tensor, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One step.

        :param inputs: ``[B, n, input_dim]``.
        :param hidden: ``[B, n, hidden_dim]``.
        :return: Q-values ``[B, n, A]`` and the new hidden state ``[B, n, hidden_dim]``.
        """
        b, n, _ = inputs.shape
        x = torch.relu(self.fc1(inputs.reshape(b * n, -1)))  # [B*n, H]
        h = self.rnn(x, hidden.reshape(b * n, -1))  # [B*n, H]
        return self.fc2(h).reshape(b, n, -1), h.reshape(b, n, -1)  # [B, n, A], [B, n, H]


def build_inputs(obs: torch.Tensor, last_actions: torch.Tensor, n_actions: int, agent_id: bool) -> torch.Tensor:
    """The agent input: observation, one-hot last action, and (optionally) the one-hot agent index.

    :param obs: ``[..., n, obs_dim]``.
    :param last_actions: ``[..., n]`` long; ``-1`` means none (the first step).
    :param n_actions: A.
    :param agent_id: append the fixed one-hot agent index (the baselines do, as PyMARL2).
    :return: ``[..., n, input_dim]``.
    """
    onehot = torch.nn.functional.one_hot(last_actions.clamp(min=0), n_actions).to(obs.dtype)  # [..., n, A]
    onehot = onehot * (last_actions >= 0).unsqueeze(-1).to(obs.dtype)
    parts = [obs, onehot]
    if agent_id:
        n = obs.shape[-2]
        eye = torch.eye(n, dtype=obs.dtype, device=obs.device).expand(*obs.shape[:-1], n)  # [..., n, n]
        parts.append(eye)
    return torch.cat(parts, dim=-1)


def input_dim(obs_dim: int, n_actions: int, n_agents: int, agent_id: bool) -> int:
    """:return: the width of :func:`build_inputs`' output."""
    return obs_dim + n_actions + (n_agents if agent_id else 0)
