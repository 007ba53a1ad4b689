"""CAID's part of the learner: identities, regulated Q-values and ``s_hat = (s, c_hat)`` for the mixer (Eq. 7)."""

from __future__ import annotations

import torch
from torch import nn

from caid_algo.common.buffer import EpisodeBatch

IDENTITY_MODES = ("sampled", "greedy", "index", "random", "none")
TARGET_IDENTITY_MODES = ("sampled", "greedy")  # how the target pass of identities="sampled" picks its own


def episode_identities(
    mode: str, batch: EpisodeBatch, modules: nn.ModuleDict, memory: torch.Tensor | None, valid: torch.Tensor
) -> torch.Tensor | None:
    """The identities of every agent at every step.

    :param mode: ``sampled`` (Eqs. 5, 8), ``greedy`` (argmax, still straight-through), ``index``
        (identity ``i`` for agent ``i``), ``random`` (a permutation drawn per episode, fixed over
        its steps) or ``none`` (no identities, no regulator).
    :param memory: the encoder's tokens ``[V, n + 1, D]`` of the valid steps (for ``sampled``/``greedy``).
    :param valid: ``[B, T + 1]`` bool, the steps that hold an observation of the episode.
    :return: ``[B, T + 1, n, n]`` (zeros on padding) or None for ``none``.
    """
    b, t1, n, _ = batch.obs.shape
    if mode in ("sampled", "greedy"):
        ids, _ = modules["decoder"](memory, sample=mode == "sampled")  # [V, n, n]
        out = ids.new_zeros(b, t1, n, n)
        out[valid] = ids
        return out
    if mode == "index":
        return torch.eye(n, device=batch.obs.device).expand(b, t1, n, n)
    if mode == "random":
        perm = torch.argsort(torch.rand(b, n, device=batch.obs.device), dim=-1)  # [B, n]
        onehot = nn.functional.one_hot(perm, n).float()  # [B, n, n]
        return onehot.unsqueeze(1).expand(b, t1, n, n)
    return None


def caid_regulate(
    qs: torch.Tensor,
    batch: EpisodeBatch,
    modules: nn.ModuleDict,
    identities: str,
    contextual_state: bool,
    steps: str = "all",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Regulated agent Q-values and the mixer's state.

    The encoder and decoder run only on the steps that are read afterwards, never on padding:
    the learner's online pass reads the steps whose action is taken (``steps="current"``: the
    transitions ``t``), its target pass the observations that follow them (``steps="next"``:
    ``t + 1``, the final observation included); ``"all"`` gives both. Elsewhere the
    identities are zero and ``c_hat`` is zero.

    :param qs: raw agent Q-values ``[B, T + 1, n, A]``.
    :param steps: ``"current"``, ``"next"`` or ``"all"``.
    :return: ``Q_hat`` ``[B, T + 1, n, A]`` (Eq. 6) and ``state_hat`` ``[B, T + 1, d (+ D)]``.
    """
    b, t1, n, _ = batch.obs.shape
    filled = batch.mask[..., 0] > 0  # [B, T]
    valid = torch.zeros(b, t1, dtype=torch.bool, device=qs.device)
    if steps in ("current", "all"):
        valid[:, :-1] |= filled
    if steps in ("next", "all"):
        valid[:, 1:] |= filled  # the observation after each transition, the final one included
    memory = context_hat = None
    if "encoder" in modules:
        memory, c_valid = modules["encoder"](batch.state[valid], batch.obs[valid])  # Eq. 2: [V, n + 1, D], [V, D]
        context_hat = c_valid.new_zeros(b, t1, c_valid.shape[-1])
        context_hat[valid] = c_valid  # [B, T + 1, D]
    ids = episode_identities(identities, batch, modules, memory, valid)
    qs_hat = qs if ids is None else modules["regulator"](qs, ids)  # Eq. 6
    state_hat = torch.cat([batch.state, context_hat], dim=-1) if contextual_state else batch.state  # [B, T + 1, d + D]
    return qs_hat, state_hat
