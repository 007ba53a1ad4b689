"""``CWQMIX`` and ``OWQMIX``: Weighted QMIX (Rashid et al., NeurIPS 2020, arxiv.org/abs/2006.10800).

QMIX's monotonic ``Q_tot`` is trained on a weighted TD loss whose target comes from an
unrestricted centralised ``Q*`` (:mod:`caid_algo.wqmix.central`), itself trained on the
unweighted TD loss; acting stays decentralised on QMIX's agents. The learner follows PyMARL2's
``max_q_learner`` (Adam, TD(lambda), Table 2's settings), which the CAID paper's baselines use.
"""

from __future__ import annotations

from abc import abstractmethod
from typing import Any, ClassVar

import torch
from torch import nn

from caid_algo.common.buffer import EpisodeBatch
from caid_algo.common.checks import check_int, check_real
from caid_algo.common.off_policy import ValueDecomposition, unroll
from caid_algo.common.runner import EnvLike
from caid_algo.common.targets import td_lambda_targets
from caid_algo.mixers import QMixer
from caid_algo.wqmix.central import (
    CENTRAL_ACTION_EMBED,
    CENTRAL_MIXING_EMBED_DIM,
    CENTRAL_RNN_HIDDEN_DIM,
    CentralMixer,
    central_agent,
)
from caid_algo.wqmix.weighting import centrally_weighted, optimistically_weighted, weighted_td_loss

__all__ = ["ALPHA", "CWQMIX", "OWQMIX", "WeightedQMIX"]

#: the default down-weighting: ``w: 0.1  # $\alpha$ in the paper`` in the authors' ``cw_qmix.yaml`` and
#: ``ow_qmix.yaml`` (oxwhirl/wqmix), unchanged in PyMARL2's copies of them
ALPHA = 0.1


def _pick(qs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Each agent's embedding of its action: ``qs [..., n, A, E]``, ``actions [..., n]`` -> ``[..., n, E]``."""
    index = actions[..., None, None].expand(*actions.shape, 1, qs.shape[-1])  # [..., n, 1, E]
    return qs.gather(-2, index).squeeze(-2)


class WeightedQMIX(ValueDecomposition):
    """The Weighted QMIX learner; :class:`CWQMIX` and :class:`OWQMIX` choose the weighting (:meth:`_weights`).

    Per batch, with ``u_hat`` the greedy joint action of QMIX's agents (over the allowed actions)
    and ``Q*_bar`` the target central network:

    - target ``y``: TD(lambda) over ``Q*_bar(s_{t+1}, u_hat_{t+1})`` (the paper's ``r + gamma Q*(s', argmax Q_tot)``);
    - QMIX loss ``0.5 sum w (Q_tot(s, u) - y)^2 / N``, the central loss ``0.5 sum (Q*(s, u) - y)^2 / N``;
      both minimised together by one Adam over all online networks (one gradient-norm clip).

    ``Q*`` is the central agent + :class:`~caid_algo.wqmix.central.CentralMixer`; both get target
    copies and are saved with the model (``online``/``target`` entries ``central_agent``, ``central_mixer``).
    The :meth:`_regulate` hook is not read: Weighted QMIX runs on QMIX's mixer alone.

    :param env: see :class:`~caid_algo.common.off_policy.ValueDecomposition`.
    :param alpha: the weight of the transitions the weighting deems not optimal, in (0, 1] (1: unweighted QMIX
        trained towards ``Q*``'s targets). Default :data:`ALPHA`, the authors' 0.1.
    :param central_mixing_embed_dim: hidden width of the central mixer (authors: 256).
    :param central_action_embed: outputs per action of the central agent (authors: 1).
    :param central_rnn_hidden_dim: GRU width of the central agent (authors: 64).
    :param kwargs: the hyperparameters of :class:`~caid_algo.common.off_policy.ValueDecomposition`.
    """

    mixer_class: ClassVar[type[nn.Module]] = QMixer

    def __init__(
        self,
        env: EnvLike | None,
        alpha: float = ALPHA,
        central_mixing_embed_dim: int = CENTRAL_MIXING_EMBED_DIM,
        central_action_embed: int = CENTRAL_ACTION_EMBED,
        central_rnn_hidden_dim: int = CENTRAL_RNN_HIDDEN_DIM,
        **kwargs: Any,
    ) -> None:
        self.alpha = check_real("alpha", alpha, low=0, high=1, low_open=True)
        self.central_mixing_embed_dim = check_int("central_mixing_embed_dim", central_mixing_embed_dim, low=1)
        self.central_action_embed = check_int("central_action_embed", central_action_embed, low=1)
        self.central_rnn_hidden_dim = check_int("central_rnn_hidden_dim", central_rnn_hidden_dim, low=1)
        super().__init__(env, **kwargs)

    def _extra_hparams(self) -> dict[str, Any]:
        return {"alpha": self.alpha, "central_mixing_embed_dim": self.central_mixing_embed_dim,
                "central_action_embed": self.central_action_embed,
                "central_rnn_hidden_dim": self.central_rnn_hidden_dim}  # fmt: skip

    def _build_extra_modules(self) -> dict[str, nn.Module]:
        d = self.dims
        embed, hidden = self.central_action_embed, self.central_rnn_hidden_dim
        agent = central_agent(d.obs_dim, d.n_actions, d.n_agents, self.obs_agent_id, embed, hidden)
        mixer = CentralMixer(d.n_agents, d.state_dim, self.central_action_embed, self.central_mixing_embed_dim)
        return {"central_agent": agent, "central_mixer": mixer}

    def _central_qs(self, modules: nn.ModuleDict, batch: EpisodeBatch) -> torch.Tensor:
        """The central agent's action embeddings over whole episodes: ``[B, T + 1, n, A, E]``."""
        a = self.dims.n_actions
        out = unroll(modules["central_agent"], batch, a, self.obs_agent_id)  # [B, T + 1, n, A * E]
        return out.reshape(*out.shape[:-1], a, self.central_action_embed)

    @abstractmethod
    def _weights(
        self, batch: EpisodeBatch, greedy: torch.Tensor, q_tot: torch.Tensor, targets: torch.Tensor,
        qstar_greedy: torch.Tensor,
    ) -> torch.Tensor:  # fmt: skip
        """The weight of each transition in the QMIX loss.

        :param batch: the sampled episodes.
        :param greedy: QMIX's greedy joint actions ``u_hat`` ``[B, T, n]``.
        :param q_tot: ``Q_tot(s, u)`` of the actions taken ``[B, T, 1]`` (detached).
        :param targets: ``y`` ``[B, T, 1]``.
        :param qstar_greedy: ``Q*_bar(s, u_hat)`` ``[B, T, 1]``.
        :return: ``[B, T, 1]``.
        """

    def _loss(self, batch: EpisodeBatch) -> tuple[torch.Tensor, dict[str, float]]:
        n_actions, mask = self.dims.n_actions, batch.mask
        qs = unroll(self.agent, batch, n_actions, self.obs_agent_id)  # [B, T + 1, n, A]
        central_qs = self._central_qs(self.online, batch)  # [B, T + 1, n, A, E]
        with torch.no_grad():
            target_central_qs = self._central_qs(self.target, batch)
        # QMIX's Q_tot of the actions taken: [B, T, 1]
        chosen = qs[:, :-1].gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)  # [B, T, n]
        q_tot = self.mixer(chosen, batch.state[:, :-1])
        # u_hat = argmax_u Q_tot: by monotonicity each agent's own argmax over its allowed actions (double Q: online)
        greedy = qs.detach().masked_fill(batch.action_mask == 0, -torch.inf).argmax(-1)  # [B, T + 1, n]
        with torch.no_grad():
            qstar_greedy = self.target["central_mixer"](_pick(target_central_qs, greedy), batch.state)  # [B, T + 1, 1]
        # TD(lambda) target from Q* at QMIX's greedy joint actions (truncations bootstrap, terminations do not)
        targets = td_lambda_targets(batch.rewards, batch.terminated, mask, qstar_greedy, self.gamma, self.td_lambda)
        # Q* of the actions taken: [B, T, 1]
        qstar_taken = self.online["central_mixer"](_pick(central_qs[:, :-1], batch.actions), batch.state[:, :-1])
        weights = self._weights(batch, greedy[:, :-1], q_tot.detach(), targets, qstar_greedy[:, :-1])
        qmix_loss = weighted_td_loss(q_tot - targets, weights, mask)
        central_loss = weighted_td_loss(qstar_taken - targets, torch.ones_like(weights), mask)
        n_mask = mask.sum()
        td_error = (q_tot - targets) * mask
        return qmix_loss + central_loss, {
            "td_error_abs": (td_error.abs().sum() / n_mask).item(),
            "q_taken_mean": ((q_tot * mask).sum() / n_mask).item(),
            "target_mean": ((targets * mask).sum() / n_mask).item(),
            "qmix_loss": qmix_loss.item(),
            "central_loss": central_loss.item(),
            "weight_mean": ((weights * mask).sum() / n_mask).item(),
        }


class CWQMIX(WeightedQMIX):
    """CW-QMIX, centrally weighted: ``w = 1`` if ``u = u_hat`` or ``y > Q*_bar(s, u_hat)``, else ``alpha``.

    ``u_hat`` is QMIX's greedy joint action, ``Q*_bar`` the target central network (the paper's
    Sec. 5 and the authors' ``max_q_learner`` with ``hysteretic_qmix: False``). Parameters: see
    :class:`WeightedQMIX`.
    """

    def _weights(
        self, batch: EpisodeBatch, greedy: torch.Tensor, q_tot: torch.Tensor, targets: torch.Tensor,
        qstar_greedy: torch.Tensor,
    ) -> torch.Tensor:  # fmt: skip
        return centrally_weighted(batch.actions, greedy, targets, qstar_greedy, self.alpha)


class OWQMIX(WeightedQMIX):
    """OW-QMIX, optimistically weighted: ``w = 1`` where ``Q_tot(s, u) < y``, else ``alpha``.

    The paper's Sec. 5 and the authors' ``max_q_learner`` with ``hysteretic_qmix: True``.
    Parameters: see :class:`WeightedQMIX`.
    """

    def _weights(
        self, batch: EpisodeBatch, greedy: torch.Tensor, q_tot: torch.Tensor, targets: torch.Tensor,
        qstar_greedy: torch.Tensor,
    ) -> torch.Tensor:  # fmt: skip
        return optimistically_weighted(q_tot, targets, self.alpha)
