"""``ROMA``: role-oriented MARL on QMIX (Wang, Dong, Lesser and Zhang, ICML 2020, arxiv.org/abs/2003.08039)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from caid_algo.common.agent import build_inputs, input_dim
from caid_algo.common.buffer import EpisodeBatch
from caid_algo.common.checks import check_bool, check_choice, check_int, check_real
from caid_algo.common.off_policy import ValueDecomposition
from caid_algo.common.runner import EnvLike
from caid_algo.mixers import QMixer
from caid_algo.roma.agent import RoleAgent
from caid_algo.roma.losses import identifiability_loss, specialisation_loss
from caid_algo.roma.role import RoleNetworks

#: the authors' defaults: ``src/config/algs/qmix_smac_latent.yaml`` of github.com/TonghanWang/ROMA (their SMAC config)
ROMA_DEFAULTS: dict[str, int | float | bool] = {
    "latent_dim": 3,  # latent_dim
    "role_hidden_dim": 16,  # NN_HIDDEN_SIZE
    "var_floor": 0.002,  # var_floor
    "kl_loss_weight": 1e-4,  # kl_loss_weight
    "h_loss_weight": 1e-4,  # h_loss_weight (the entropy part of the cross-entropy)
    "dis_loss_weight": 1e-3,  # dis_loss_weight
    "soft_constraint_weight": 1.0,  # soft_constraint_weight
    "dis_time": 0,  # dis_time: env steps before the specialisation term starts (step schedule)
    "dis_sigmoid": False,  # dis_sigmoid: the sigmoid schedule instead
}
TEST_ROLES = ("mean", "sample")


class ROMA(ValueDecomposition):
    """ROMA ("ROMA: Multi-Agent Reinforcement Learning with Emergent Roles", ICML 2020) on QMIX.

    Each agent draws a role ``rho ~ N(mean, var)`` from its own input (observation, last action,
    agent index) with the role encoder of :class:`~caid_algo.roma.role.RoleNetworks`; the role
    generates the agent's utility head (:class:`~caid_algo.roma.agent.RoleAgent`), at acting time
    and in both training passes (the target pass with the target encoder, as the authors' target
    controller). The loss is the TD(lambda) loss of :class:`~caid_algo.common.off_policy.ValueDecomposition`
    plus the identifiability term and ``w_d(t)`` times the specialisation term
    (:mod:`caid_algo.roma.losses`), all minimised by one Adam step. Training defaults are Table 2
    (:data:`caid_algo.common.defaults.TABLE2`), ROMA's own the authors' (:data:`ROMA_DEFAULTS`).

    Roles are sampled while collecting (any epsilon > 0); greedy acting (``predict(deterministic=True)``,
    :meth:`evaluate`) takes the mean role with ``test_role="mean"``, or samples as the authors'
    code does at test time with ``test_role="sample"`` (drawing from torch's generator).

    :param env: see :class:`~caid_algo.common.off_policy.ValueDecomposition`.
    :param latent_dim: width of the role embedding.
    :param role_hidden_dim: width of the role networks and of the hypernetwork (the authors' ``NN_HIDDEN_SIZE``).
    :param var_floor: the least variance of the role distribution and of the posterior (> 0).
    :param kl_loss_weight: weight of ``KL(p(rho | o) || q(rho | tau, o))`` in the identifiability term.
    :param h_loss_weight: weight of the role distribution's entropy in the identifiability term.
    :param dis_loss_weight: ``w_d``, the weight of the specialisation term (0: none).
    :param soft_constraint_weight: weight of the clipped ``I + d`` constraint inside the specialisation term.
    :param dis_time: env steps after which the specialisation term is on (the authors' step schedule).
    :param dis_sigmoid: use the authors' sigmoid schedule ``w_d / (1 + exp((1e7 - t) / 2e6))`` instead.
    :param test_role: ``"mean"`` or ``"sample"``: the role of greedy acting.
    :param kwargs: the hyperparameters of :class:`~caid_algo.common.off_policy.ValueDecomposition`.
    """

    mixer_class: ClassVar[type[nn.Module]] = QMixer

    def __init__(
        self,
        env: EnvLike | None,
        latent_dim: int = int(ROMA_DEFAULTS["latent_dim"]),
        role_hidden_dim: int = int(ROMA_DEFAULTS["role_hidden_dim"]),
        var_floor: float = ROMA_DEFAULTS["var_floor"],
        kl_loss_weight: float = ROMA_DEFAULTS["kl_loss_weight"],
        h_loss_weight: float = ROMA_DEFAULTS["h_loss_weight"],
        dis_loss_weight: float = ROMA_DEFAULTS["dis_loss_weight"],
        soft_constraint_weight: float = ROMA_DEFAULTS["soft_constraint_weight"],
        dis_time: int = int(ROMA_DEFAULTS["dis_time"]),
        dis_sigmoid: bool = bool(ROMA_DEFAULTS["dis_sigmoid"]),
        test_role: str = "mean",
        **kwargs: Any,
    ) -> None:
        self._roma = {
            "latent_dim": check_int("latent_dim", latent_dim, low=1),
            "role_hidden_dim": check_int("role_hidden_dim", role_hidden_dim, low=1),
            "var_floor": check_real("var_floor", var_floor, low=0, low_open=True),
            "kl_loss_weight": check_real("kl_loss_weight", kl_loss_weight, low=0),
            "h_loss_weight": check_real("h_loss_weight", h_loss_weight, low=0),
            "dis_loss_weight": check_real("dis_loss_weight", dis_loss_weight, low=0),
            "soft_constraint_weight": check_real("soft_constraint_weight", soft_constraint_weight, low=0),
            "dis_time": check_int("dis_time", dis_time, low=0),
            "dis_sigmoid": check_bool("dis_sigmoid", dis_sigmoid),
            "test_role": check_choice("test_role", test_role, TEST_ROLES),
        }
        self._sample_roles = True  # False only while greedy acting takes the mean role
        super().__init__(env, **kwargs)

    def _extra_hparams(self) -> dict[str, Any]:
        return dict(self._roma)

    # ------------------------------------------------------------------ model
    def _base_input_dim(self) -> int:
        d = self.dims
        return input_dim(d.obs_dim, d.n_actions, d.n_agents, self.obs_agent_id)

    def _build_agent(self, base_input_dim: int, hidden_dim: int) -> RoleAgent:
        r = self._roma
        latent = r["latent_dim"]
        return RoleAgent(base_input_dim + latent, latent, self.dims.n_actions, hidden_dim, r["role_hidden_dim"])

    def _build_extra_modules(self) -> dict[str, nn.Module]:
        r = self._roma
        nets = RoleNetworks(
            self._base_input_dim(), self.agent.hidden_dim, r["latent_dim"], r["role_hidden_dim"], r["var_floor"]
        )
        return {"roles": nets}

    def _agent_inputs(self, obs: torch.Tensor, last_actions: torch.Tensor, modules: nn.ModuleDict) -> torch.Tensor:
        # each agent's role from its own input: decentralised, as the rest of its input
        base = build_inputs(obs, last_actions, self.dims.n_actions, self.obs_agent_id)  # [..., n, in]
        return torch.cat([base, modules["roles"].roles(base, sample=self._sample_roles)], dim=-1)  # [..., n, in + L]

    @torch.no_grad()
    def _act(
        self, obs: dict[str, NDArray[Any]], hidden: torch.Tensor, last: torch.Tensor, epsilon: float
    ) -> tuple[NDArray[np.int64], torch.Tensor]:
        # exploring: sampled roles (the authors'); greedy: the mean role unless test_role="sample"
        self._sample_roles = epsilon > 0 or self._roma["test_role"] == "sample"
        try:
            return super()._act(obs, hidden, last, epsilon)
        finally:
            self._sample_roles = True

    def _skip_step_draws(self, n_envs: int) -> None:
        # the unbroken run's skipped step also draws its roles' noise from torch's generator (in _agent_inputs):
        # the same draw here, so that the resumed run's role noise and the unbroken run's stay in step
        if self.exploration_rate > 0 or self._roma["test_role"] == "sample":
            torch.randn(n_envs, self.dims.n_agents, self._roma["latent_dim"], device=self.device)
        super()._skip_step_draws(n_envs)

    # ------------------------------------------------------------------ learner
    def specialisation_weight(self) -> float:
        """``w_d(t)`` at the current env step: the authors' step schedule (``dis_time``) or sigmoid."""
        r, t = self._roma, self.num_timesteps
        if r["dis_sigmoid"]:
            return r["dis_loss_weight"] / (1.0 + math.exp((1e7 - t) / 2e6))
        return r["dis_loss_weight"] if t > r["dis_time"] else 0.0

    def _loss(self, batch: EpisodeBatch) -> tuple[torch.Tensor, dict[str, float]]:
        td_loss, stats = super()._loss(batch)
        reg, role_stats = self.role_losses(batch)
        return td_loss + reg, {"td_loss": td_loss.item(), **stats, **role_stats}

    def role_losses(self, batch: EpisodeBatch) -> tuple[torch.Tensor, dict[str, float]]:
        """The identifiability and (weighted) specialisation terms over the batch's transitions.

        The role distributions, posteriors and a fresh reparameterised sample of the roles are
        taken at every step whose action is taken; the posterior reads the agent's GRU state
        before the step, detached (as the authors' ``h_in.detach()``), recomputed here without
        gradient by the online GRU, which does not read the role.

        :return: the regulariser (a scalar with gradient) and its parts to log.
        """
        b, _, n, _ = batch.obs.shape
        first = torch.full((b, 1, n), -1, dtype=torch.long, device=batch.obs.device)
        last_actions = torch.cat([first, batch.actions], dim=1)[:, :-1]  # [B, T, n]
        inputs = build_inputs(batch.obs[:, :-1], last_actions, self.dims.n_actions, self.obs_agent_id)  # [B, T, n, in]
        valid = batch.mask[..., 0] > 0  # [B, T]
        agent: RoleAgent = self.agent
        with torch.no_grad():
            hidden, before = agent.init_hidden(b, n), []
            for t in range(inputs.shape[1]):
                before.append(hidden)
                hidden = agent.recur(inputs[:, t], hidden)
            trajectory = torch.stack(before, dim=1)  # [B, T, n, H]
        nets: RoleNetworks = self.online["roles"]
        mean, var = nets.encoder(inputs)  # [B, T, n, L]
        post_mean, post_var = nets.posterior(torch.cat([trajectory, inputs], dim=-1))
        r = self._roma
        ce = identifiability_loss(mean, var, post_mean, post_var, valid, r["kl_loss_weight"], r["h_loss_weight"])
        weight = self.specialisation_weight()
        if weight > 0:
            roles = mean + var.sqrt() * torch.randn_like(mean)
            dis = specialisation_loss(
                roles, mean, var, nets.pair_dissimilarity(roles), valid, r["soft_constraint_weight"]
            )
        else:
            dis = torch.zeros((), device=mean.device)
        keep = valid[..., None, None].expand_as(var)
        return ce + weight * dis, {
            "ce_loss": ce.item(),
            "dis_loss": dis.item(),
            "dis_weight": weight,
            "role_var_mean": var[keep].mean().item() if bool(keep.any()) else 0.0,
        }
