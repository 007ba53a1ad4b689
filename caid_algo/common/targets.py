"""TD(lambda) targets over padded episodes: pure tensor functions."""

from __future__ import annotations

import torch


def td_lambda_targets(
    rewards: torch.Tensor,
    terminated: torch.Tensor,
    mask: torch.Tensor,
    target_qs: torch.Tensor,
    gamma: float,
    td_lambda: float,
) -> torch.Tensor:
    """The lambda-return of each step, built backwards.

    ``G_t = r_t + gamma (1 - term_t) [(1 - lambda m_{t+1}) Q_{t+1} + lambda m_{t+1} G_{t+1}]``,
    where ``m_{t+1}`` says whether step ``t + 1`` is a transition of the same episode. The last
    step of an episode therefore bootstraps fully from ``Q_{t+1}`` (the value of its final
    observation) unless it terminated: truncations bootstrap, terminations do not. With every
    episode filled to the end this equals PyMARL2's ``build_td_lambda_targets``.

    :param rewards: ``[B, T, 1]`` team rewards.
    :param terminated: ``[B, T, 1]`` 1 where the step ended the episode by termination.
    :param mask: ``[B, T, 1]`` 1 on the episode's transitions, 0 on padding.
    :param target_qs: ``[B, T + 1, 1]`` target ``Q_tot`` of each observation (index ``t + 1`` is
        the observation after step ``t``).
    :param gamma: discount.
    :param td_lambda: lambda; 0 gives one-step targets.
    :return: ``[B, T, 1]`` targets (0 on padding).
    """
    t_len = rewards.shape[1]
    next_mask = torch.cat([mask[:, 1:], torch.zeros_like(mask[:, :1])], dim=1)  # [B, T, 1]
    returns = torch.zeros_like(rewards)
    g_next = torch.zeros_like(rewards[:, 0])  # [B, 1]
    for t in reversed(range(t_len)):
        lam = td_lambda * next_mask[:, t]
        bootstrap = (1.0 - lam) * target_qs[:, t + 1] + lam * g_next
        g = rewards[:, t] + gamma * (1.0 - terminated[:, t]) * bootstrap
        returns[:, t] = g * mask[:, t]
        g_next = returns[:, t]
    return returns
