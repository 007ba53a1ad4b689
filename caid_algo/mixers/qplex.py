"""QPLEX: duplex dueling with multi-head attention over (state, joint action) (Wang et al., ICLR 2021).

PyMARL2's ``dmaq_general`` with ``DMAQ_SI_Weight`` (``num_kernel`` 4, 2-layer
hypernetworks of width 64, ``is_minus_one``, attention over the joint action).
"""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import nn

from caid_algo.common.defaults import TABLE2


def _mlp(inp: int, hidden: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, out))


class QPLEXMixer(nn.Module):
    """``Q_tot = sum_i Q'_i + sum_i (Q'_i - max Q'_i).detach() (lambda_i(s, u) - 1)``, ``Q'_i = |w_i(s)| Q_i + v_i(s)``.

    Called with only ``(agent_qs, state)`` it returns the value part ``sum_i Q'_i``, which is
    ``Q_tot`` at the greedy joint action (the advantage part vanishes there); the learner
    passes ``actions_onehot`` and ``max_qs`` for the actions taken.

    :param n_agents: n.
    :param state_dim: d.
    :param n_actions: A (for the joint-action input of the attention).
    :param hypernet_embed: hidden width of every hypernetwork.
    :param num_kernel: attention heads.
    """

    needs_actions = True
    #: the ``policy_kwargs`` keys this mixer reads (its width is ``hypernet_embed`` throughout)
    size_keys: ClassVar[tuple[str, ...]] = ("hypernet_embed",)

    def __init__(
        self,
        n_agents: int,
        state_dim: int,
        n_actions: int,
        hypernet_embed: int = TABLE2.hypernet_embed,
        num_kernel: int = 4,
        **_: int,
    ) -> None:
        super().__init__()
        self.n_agents = n_agents
        self.hyper_w = _mlp(state_dim, hypernet_embed, n_agents)
        self.hyper_v = _mlp(state_dim, hypernet_embed, n_agents)
        self.keys = nn.ModuleList(_mlp(state_dim, hypernet_embed, 1) for _ in range(num_kernel))
        self.agents = nn.ModuleList(_mlp(state_dim, hypernet_embed, n_agents) for _ in range(num_kernel))
        action_in = state_dim + n_agents * n_actions
        self.actions = nn.ModuleList(_mlp(action_in, hypernet_embed, n_agents) for _ in range(num_kernel))

    def _lambda(self, state: torch.Tensor, actions_onehot: torch.Tensor) -> torch.Tensor:
        """Importance weights ``lambda_i(s, u)`` ``[N, n]`` from the attention kernels."""
        joint = torch.cat([state, actions_onehot], dim=-1)  # [N, d + n * A]
        heads = [
            (key(state).abs() + 1e-10) * torch.sigmoid(agent(state)) * torch.sigmoid(action(joint))
            for key, agent, action in zip(self.keys, self.agents, self.actions)
        ]
        return torch.stack(heads, dim=1).sum(dim=1)  # [N, n]

    def forward(
        self,
        agent_qs: torch.Tensor,
        state: torch.Tensor,
        *,
        actions_onehot: torch.Tensor | None = None,
        max_qs: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """:param agent_qs: ``[B, T, n]``. :param state: ``[B, T, d]``.
        :param actions_onehot: ``[B, T, n, A]`` joint action of ``agent_qs``, or None for the value part only.
        :param max_qs: ``[B, T, n]`` each agent's greedy Q (needed with ``actions_onehot``).
        :return: ``[B, T, 1]``.
        """
        b, t, n = agent_qs.shape
        s = state.reshape(b * t, -1)  # [N, d]
        w = self.hyper_w(s).abs() + 1e-10  # [N, n]
        v = self.hyper_v(s)  # [N, n]
        qs = w * agent_qs.reshape(b * t, n) + v  # [N, n]
        q_tot = qs.sum(dim=-1, keepdim=True)  # [N, 1]
        if actions_onehot is not None:
            if max_qs is None:
                raise ValueError("QPLEXMixer needs max_qs together with actions_onehot")
            max_t = w * max_qs.reshape(b * t, n) + v  # [N, n]
            adv = (qs - max_t).detach()  # [N, n]
            lam = self._lambda(s, actions_onehot.reshape(b * t, -1))  # [N, n]
            q_tot = q_tot + (adv * (lam - 1.0)).sum(dim=-1, keepdim=True)
        return q_tot.reshape(b, t, 1)  # [B, T, 1]
