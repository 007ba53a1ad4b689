"""``RODE``: learning roles to decompose multi-agent tasks (Wang et al., ICLR 2021, arxiv.org/abs/2010.01523)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from caid_algo.common.buffer import EpisodeBatch
from caid_algo.common.checks import check_int
from caid_algo.common.off_policy import ValueDecomposition
from caid_algo.common.runner import EnvLike, JointDims
from caid_algo.common.targets import td_lambda_targets
from caid_algo.mixers import QMixer
from caid_algo.rode.action_repr import ActionRepresentation
from caid_algo.rode.clustering import action_roles, kmeans, role_action_mask, role_action_spaces
from caid_algo.rode.role_agent import RODEAgent
from caid_algo.rode.segments import role_segments

__all__ = ["RODE", "RODE_DEFAULTS"]

#: the authors' defaults (``src/config/algs/rode.yaml`` of github.com/TonghanWang/RODE)
RODE_DEFAULTS: dict[str, int] = {
    "n_role_clusters": 5,  # n_role_clusters (k of the k-means; fewer where the env has fewer actions)
    "role_interval": 5,  # role_interval (c: a role is re-selected every c steps)
    "action_latent_dim": 20,  # action_latent_dim (D, the width of z_a and of the role representations)
    "state_latent_dim": 32,  # state_latent_dim (S, the forward model's observation latent)
    "role_action_spaces_update_start": 50_000,  # env steps before the one clustering
}


def _at(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Per-episode time indexing: ``x [B, T, ...]``, ``index [B, S]`` long -> ``[B, S, ...]``."""
    idx = index.reshape(*index.shape, *([1] * (x.dim() - 2))).expand(*index.shape, *x.shape[2:])
    return x.gather(1, idx)


class RODE(ValueDecomposition):
    """RODE (Wang, Gupta, Mahajan, Peng, Whiteson and Zhang, ICLR 2021) on PyMARL2's learner settings (Table 2).

    - Action representations ``z_a`` (:class:`~caid_algo.rode.action_repr.ActionRepresentation`) are learnt
      from the start by predicting each agent's next observation and the reward, in their own step after
      each TD step, until the clustering.
    - After ``role_action_spaces_update_start`` env steps, k-means on ``z_a`` splits the actions into
      ``K = n_role_clusters`` role action spaces (by default the authors' 5, or the number of actions where
      that is fewer), once (as the authors, who never redo it);
      the role representations become the mean ``z`` of their actions, the targets are copied and the
      exploration anneal restarts (the authors' epsilon reset).
    - Every ``role_interval`` steps each agent picks a role, epsilon-greedy on
      ``Q_beta(tau, rho_j) = f_beta(h_beta) . z_rho_j``; in between it holds it (the role and the step
      within the interval are part of the recurrent state ``predict`` returns).
    - Its role's policy acts epsilon-greedily on ``Q(tau, a) = z_a . W_rho h`` over the role's actions that
      the env allows (all the env allows where that is none of the role's actions).
    - Loss: QMIX's TD(lambda) loss on the actions plus the role selector's TD(lambda) loss over the
      c-step segments (summed rewards, its own QMIX mixer ``role_mixer``), both with double Q.

    Before the clustering ``z_a`` and the role representations are all ones, as in the authors' code,
    so every action and every role has the same value: agents act on exploration and ties (the first
    allowed action). Defaults: Table 2 (:data:`~caid_algo.common.defaults.TABLE2`) for training,
    :data:`RODE_DEFAULTS` (the authors' ``rode.yaml``) for RODE's own parts. See docs/baselines/rode.md.

    :param env: see :class:`~caid_algo.common.off_policy.ValueDecomposition`.
    :param n_role_clusters: k of the k-means, from 1 to the env's number of actions (k-means needs an action
        per cluster); ``None``: the authors' 5, or the number of actions where the env has fewer.
    :param role_interval: c, the steps between role selections (>= 1).
    :param action_latent_dim: D, the width of the action and role representations.
    :param state_latent_dim: S, the forward model's observation latent width.
    :param role_action_spaces_update_start: env steps before the clustering (>= 0).
    :param kwargs: the hyperparameters of :class:`~caid_algo.common.off_policy.ValueDecomposition`.
    """

    mixer_class: ClassVar[type[nn.Module]] = QMixer

    def __init__(
        self,
        env: EnvLike | None,
        n_role_clusters: int | None = None,
        role_interval: int = RODE_DEFAULTS["role_interval"],
        action_latent_dim: int = RODE_DEFAULTS["action_latent_dim"],
        state_latent_dim: int = RODE_DEFAULTS["state_latent_dim"],
        role_action_spaces_update_start: int = RODE_DEFAULTS["role_action_spaces_update_start"],
        **kwargs: Any,
    ) -> None:
        k = None if n_role_clusters is None else check_int("n_role_clusters", n_role_clusters, low=1)
        self._rode = {
            "n_role_clusters": k,
            "role_interval": check_int("role_interval", role_interval, low=1),
            "action_latent_dim": check_int("action_latent_dim", action_latent_dim, low=1),
            "state_latent_dim": check_int("state_latent_dim", state_latent_dim, low=1),
            "role_action_spaces_update_start": check_int(
                "role_action_spaces_update_start", role_action_spaces_update_start, low=0
            ),
        }
        super().__init__(env, **kwargs)

    def _extra_hparams(self) -> dict[str, Any]:
        return dict(self._rode)

    @classmethod
    def _hparams_from_file(cls, hparams: dict[str, Any], dims: JointDims, format_version: int) -> dict[str, Any]:
        """Format 2 files: before RODE refused an ``n_role_clusters`` above the number of actions, it ran that
        many roles as ``min(n_role_clusters, n_actions)`` (the old default 5 on a 3-action env ran 3); read as such."""
        k = hparams.get("n_role_clusters")
        if format_version == 2 and type(k) is int and k > dims.n_actions:
            return {**hparams, "n_role_clusters": dims.n_actions}
        return hparams

    # ------------------------------------------------------------------ model
    @property
    def n_roles(self) -> int:
        """K: ``n_role_clusters``, or where that was left ``None`` the authors' 5 capped at the number of actions."""
        k = self._rode["n_role_clusters"]
        return min(RODE_DEFAULTS["n_role_clusters"], self.dims.n_actions) if k is None else k

    def _build_agent(self, base_input_dim: int, hidden_dim: int) -> RODEAgent:
        r = self._rode
        if r["n_role_clusters"] is not None and r["n_role_clusters"] > self.dims.n_actions:
            default = RODE_DEFAULTS["n_role_clusters"]
            raise ValueError(
                f"n_role_clusters must be at most the env's number of actions ({self.dims.n_actions}; k-means "
                f"needs an action per cluster), got {r['n_role_clusters']}; None takes min({default}, n_actions)"
            )
        return RODEAgent(base_input_dim, hidden_dim, self.dims.n_actions, self.n_roles, r["action_latent_dim"],
                         r["role_interval"])  # fmt: skip

    def _build_extra_modules(self) -> dict[str, nn.Module]:
        d, pk, r = self.dims, self.policy_kwargs, self._rode
        mix_kwargs = {k: pk[k] for k in ("mixing_embed_dim", "hypernet_embed") if k in pk}
        model = ActionRepresentation(d.obs_dim, d.n_actions, d.n_agents, r["action_latent_dim"], r["state_latent_dim"])
        return {"role_mixer": QMixer(d.n_agents, d.state_dim, **mix_kwargs), "action_model": model}

    @property
    def clustered(self) -> bool:
        """Whether the role action spaces have been clustered (they are, once, after the first N steps)."""
        return self.agent.clustered

    @property
    def role_action_spaces(self) -> torch.Tensor:
        """``[K, A]`` 0/1: each role's actions (all ones before the clustering)."""
        return self.agent.policies.spaces.clone()

    @torch.no_grad()
    def cluster_actions(self) -> NDArray[np.int64]:
        """Cluster the current action representations into the role action spaces now (``learn`` does it once).

        Sets ``z_a``, the role action spaces and the role representations (their mean ``z``) in the
        online networks, copies them to the targets and restarts the exploration anneal.

        :return: each action's role ``[A]``.
        """
        z = self.online["action_model"]()  # [A, D]
        labels = kmeans(z.cpu().numpy(), self.n_roles)
        spaces = role_action_spaces(labels, self.n_roles).to(z)  # [K, A]
        agent: RODEAgent = self.agent
        agent.policies.action_repr.copy_(z)
        agent.policies.spaces.copy_(spaces)
        agent.selector.role_latent.copy_(spaces @ z / spaces.sum(-1, keepdim=True))
        agent.clustered_at.fill_(self.num_timesteps)
        self._update_target()  # the authors copy every target at the clustering
        self._last_target_episode = self.n_episodes
        return labels

    @property
    def exploration_rate(self) -> float:
        """Epsilon (actions and roles): linear over ``exploration_steps``, restarted at the clustering (the authors)."""
        start = int(self.agent.clustered_at)
        start = start if 0 <= start <= self.num_timesteps else 0
        frac = min(1.0, (self.num_timesteps - start) / max(self.exploration_steps, 1))
        return self.exploration_initial_eps + frac * (self.exploration_final_eps - self.exploration_initial_eps)

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def _act(
        self, obs: dict[str, NDArray[Any]], hidden: torch.Tensor, last: torch.Tensor, epsilon: float
    ) -> tuple[NDArray[np.int64], torch.Tensor]:
        """Roles every c steps, then actions within them, both epsilon-greedy (decentralised).

        :param obs: batched joint observation (``obs`` ``[B, n, o]``, ``action_mask`` ``[B, n, A]``).
        :param hidden: the packed state ``[B, n, 2H + 2]`` (:class:`~caid_algo.rode.role_agent.RODEAgent`).
        :return: actions ``[B, n]`` and the new packed state.
        """
        agent: RODEAgent = self.agent
        o = torch.as_tensor(obs["obs"], dtype=torch.float32, device=self.device)
        avail = torch.as_tensor(np.asarray(obs["action_mask"]), device=self.device)
        inputs = self._agent_inputs(o, last, self.online)
        h_policy, h_selector, role, phase, role_values = agent(inputs, hidden)
        new_role = role_values.argmax(-1)  # [B, n]
        if epsilon > 0:  # a uniform role with probability epsilon (the authors' DotSelector)
            random_role = torch.as_tensor(self.rng.random(role_values.shape), device=self.device).argmax(-1)
            explore = torch.as_tensor(self.rng.random(new_role.shape) < epsilon, device=self.device)
            new_role = torch.where(explore, random_role, new_role)
        role = torch.where(phase == 0, new_role, role)
        allowed = role_action_mask(agent.policies.spaces, role, avail)  # [B, n, A]
        q = agent.policies.q_values(h_policy, role).masked_fill(~allowed, -torch.inf)
        actions = q.argmax(-1)
        if epsilon > 0:  # uniform over the allowed actions of the role
            draws = torch.as_tensor(self.rng.random(avail.shape), device=self.device).masked_fill(~allowed, -1.0)
            explore = torch.as_tensor(self.rng.random(actions.shape) < epsilon, device=self.device)
            actions = torch.where(explore, draws.argmax(-1), actions)
        hidden = agent.pack(h_policy, h_selector, role, (phase + 1) % agent.role_interval)
        return actions.cpu().numpy().astype(np.int64), hidden

    def _skip_step_draws(self, n_envs: int) -> None:
        # the role draws _act makes before its action draws (which the base replays)
        if self.exploration_rate > 0:
            self.rng.random((n_envs, self.dims.n_agents, self.n_roles))
            self.rng.random((n_envs, self.dims.n_agents))
        super()._skip_step_draws(n_envs)

    # ------------------------------------------------------------------ learner
    def _unroll(self, agent: RODEAgent, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both GRUs over whole episodes: ``[B, T + 1, n, in]`` -> ``h_policy``, ``h_selector`` ``[B, T + 1, n, H]``."""
        b, t1, n, _ = inputs.shape
        h_policy = h_selector = inputs.new_zeros(b, n, agent.rnn_hidden_dim)
        policy, selector = [], []
        for t in range(t1):
            h_policy = agent.policies.step(inputs[:, t], h_policy)
            h_selector = agent.selector.step(inputs[:, t], h_selector)
            policy.append(h_policy)
            selector.append(h_selector)
        return torch.stack(policy, 1), torch.stack(selector, 1)

    def _loss(self, batch: EpisodeBatch) -> tuple[torch.Tensor, dict[str, float]]:
        """QMIX's TD(lambda) loss on the role policies plus the role selector's on the c-step segments.

        The buffer stores no roles: the role of a segment is the role whose action space holds the
        action taken at its first step (the taken role, as acting never leaves the role's actions
        except by the empty-role fallback), and at an observation where no action was taken (the
        final one) the online selector's greedy role. See docs/baselines/rode.md.
        """
        agent, target_agent = self.agent, self.target["agent"]
        c, mask, gamma, lam = agent.role_interval, batch.mask, self.gamma, self.td_lambda
        b, t1, n, _ = batch.obs.shape
        t_len = t1 - 1
        first = torch.full((b, 1, n), -1, dtype=torch.long, device=batch.obs.device)
        last_actions = torch.cat([first, batch.actions], dim=1)  # [B, T + 1, n]
        inputs = self._agent_inputs(batch.obs, last_actions, self.online)
        h_policy, h_selector = self._unroll(agent, inputs)
        with torch.no_grad():
            target_inputs = self._agent_inputs(batch.obs, last_actions, self.target)
            target_policy, target_selector = self._unroll(target_agent, target_inputs)
        role_q = agent.selector.role_values(h_selector)  # [B, T + 1, n, K]
        with torch.no_grad():
            target_role_q = target_agent.selector.role_values(target_selector)
        lengths = mask.sum((1, 2)).long()  # [B]: L, the episode lengths
        # the role of each segment starting at d_k = k c over every observation index 0..T: [B, S1, n]
        n_seg1 = -(-t1 // c)
        starts = torch.arange(n_seg1, device=mask.device) * c  # [S1]
        taken = action_roles(agent.policies.spaces)[batch.actions[:, starts.clamp(max=t_len - 1)]]  # [B, S1, n]
        greedy_roles = role_q.detach()[:, starts].argmax(-1)  # [B, S1, n]
        acted = (starts[None] < lengths[:, None])[..., None]  # [B, S1, 1]: an action was taken at d_k
        seg_roles = torch.where(acted, taken, greedy_roles)
        roles = seg_roles[:, torch.arange(t1, device=mask.device) // c]  # [B, T + 1, n]

        # role policies: QMIX's TD(lambda) with double Q over the roles' allowed actions
        qs = agent.policies.q_values(h_policy, roles)  # [B, T + 1, n, A]
        with torch.no_grad():
            target_qs = target_agent.policies.q_values(target_policy, roles)
        chosen = qs[:, :-1].gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)  # [B, T, n]
        q_tot = self.mixer(chosen, batch.state[:, :-1])
        allowed = role_action_mask(agent.policies.spaces, roles, batch.action_mask)
        greedy = qs.detach().masked_fill(~allowed, -torch.inf).argmax(-1, keepdim=True)
        with torch.no_grad():
            target_tot = self.target["mixer"](target_qs.gather(-1, greedy).squeeze(-1), batch.state)
        targets = td_lambda_targets(batch.rewards, batch.terminated, mask, target_tot, gamma, lam)
        td_error = (q_tot - targets) * mask
        action_loss = 0.5 * td_error.pow(2).sum() / mask.sum()

        # role selector: the same on segments of c transitions (summed rewards; the authors' gamma per segment)
        seg = role_segments(batch.rewards, batch.terminated, mask, c)
        n_seg = seg.start.shape[1]
        chosen_roles = _at(role_q, seg.start).gather(-1, seg_roles[:, :n_seg, :, None]).squeeze(-1)  # [B, S, n]
        role_tot = self.online["role_mixer"](chosen_roles, _at(batch.state, seg.start))
        # at the segment's next choice, or the episode's final observation: [B, S]
        next_greedy = _at(role_q.detach(), seg.after).argmax(-1, keepdim=True)  # [B, S, n, 1]
        with torch.no_grad():
            next_max = _at(target_role_q, seg.after).gather(-1, next_greedy).squeeze(-1)
            next_tot = self.target["role_mixer"](next_max, _at(batch.state, seg.after))  # [B, S, 1]
        bootstrap = torch.cat([torch.zeros_like(next_tot[:, :1]), next_tot], dim=1)  # index k + 1: after segment k
        role_targets = td_lambda_targets(seg.rewards, seg.terminated, seg.mask, bootstrap, gamma, lam)
        role_error = (role_tot - role_targets) * seg.mask
        role_loss = 0.5 * role_error.pow(2).sum() / seg.mask.sum()

        n_mask = mask.sum()
        return action_loss + role_loss, {
            "td_error_abs": (td_error.abs().sum() / n_mask).item(),
            "q_taken_mean": ((q_tot * mask).sum() / n_mask).item(),
            "target_mean": ((targets * mask).sum() / n_mask).item(),
            "action_loss": action_loss.item(),
            "role_loss": role_loss.item(),
            "role_q_taken_mean": ((role_tot * seg.mask).sum() / seg.mask.sum()).item(),
        }

    def _after_step(self, batch: EpisodeBatch) -> dict[str, float]:
        """Until the clustering: a step of the forward model on the batch, then the clustering once it is due.

        :raises FloatingPointError: on a non-finite prediction loss (the forward model is left untouched).
        """
        if self.clustered:  # the authors stop training the representations once the roles are fixed
            return {}
        model: ActionRepresentation = self.online["action_model"]
        loss, obs_loss, r_loss = model.loss(batch.obs[:, :-1], batch.actions, batch.obs[:, 1:], batch.rewards,
                                            batch.mask)  # fmt: skip
        if not torch.isfinite(loss):
            raise FloatingPointError(
                f"non-finite prediction loss {loss.item()} at update {self.n_updates}: lower learning_rate or "
                "check the env's rewards and observations for inf/nan"
            )
        self.optimizer.zero_grad()
        loss.backward()  # reaches the forward model only (the agents read z_a from a buffer)
        grad_norm = nn.utils.clip_grad_norm_(model.parameters(), self.max_grad_norm)
        self.optimizer.step()
        stats = {"pred_obs_loss": obs_loss.item(), "pred_r_loss": r_loss.item(), "pred_grad_norm": float(grad_norm)}
        if self.num_timesteps > self._rode["role_action_spaces_update_start"]:
            self.cluster_actions()
        return stats
