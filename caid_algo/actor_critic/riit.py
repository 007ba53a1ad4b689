"""``RIIT``: PyMARL2's actor-critic with a monotonic mixing critic (Hu et al., arxiv.org/abs/2102.03479)."""

from __future__ import annotations

import copy
from typing import Any

import torch
from torch import nn

from caid_algo.actor_critic.defaults import RIIT_DEFAULTS, RIIT_SIZES
from caid_algo.actor_critic.learner import riit_actor_loss, riit_critic_loss
from caid_algo.actor_critic.networks import AgentCritic
from caid_algo.common.agent import RNNAgent, build_inputs, input_dim
from caid_algo.common.buffer import Episode, EpisodeBatch, EpisodeReplayBuffer, stack_episodes
from caid_algo.common.categorical import masked_log_softmax, masked_softmax
from caid_algo.common.checks import check_int, check_real
from caid_algo.common.defaults import TABLE2
from caid_algo.common.hparams import check_hparams, check_sizes
from caid_algo.common.off_policy import unroll
from caid_algo.common.on_policy import OnPolicyAlgorithm
from caid_algo.common.replay_file import ReplayBufferFiles
from caid_algo.common.runner import EnvLike, JointDims
from caid_algo.mixers import QMixer


def latest_episodes(buffer: EpisodeReplayBuffer, k: int, device: torch.device | str = "cpu") -> EpisodeBatch:
    """The ``k`` most recently added episodes of ``buffer``, oldest first, padded (PyMARL2's ``sample_latest``)."""
    size = len(buffer)
    if k > size:
        raise ValueError(f"buffer holds {size} episodes, cannot take the latest {k}")
    return stack_episodes([buffer.episodes[(buffer.pos - k + i) % size] for i in range(k)], device)


class RIIT(ReplayBufferFiles, OnPolicyAlgorithm):
    """RIIT (Hu et al., "Rethinking the implementation tricks and monotonicity constraint in cooperative MARL",
    arxiv.org/abs/2102.03479) as PyMARL2 defines it (``riit.yaml``: ``fmac_learner``, run ``on_off``).

    The actor is the shared GRU agent with a masked softmax policy. The critic scores each
    agent's (observation, index, action) with an MLP ``Q_i`` and mixes them with the monotonic
    QMIX mixer over the state into ``Q_tot``; it has target copies, refreshed every
    ``target_update_interval`` episodes. Every ``train_every_episodes`` episodes (the 8 envs'), once
    ``learning_starts`` episodes are stored in the replay buffer (which keeps the last
    ``buffer_size``): a critic step on ``off_batch_size`` episodes drawn uniformly, with one-step
    targets (lambda 0); then, on the ``batch_size`` latest episodes, a critic step with TD(lambda)
    targets and an actor step on ``-Q_tot(s, pi) - entropy_coef H / stopgrad(H)``
    (:mod:`caid_algo.actor_critic.learner`), the critic taking the policies' probabilities as actions.
    Actor and critic have their own Adam step sizes (one Adam, a parameter group each). Collection
    samples from the policy; :meth:`evaluate` takes the most probable allowed action (PyMARL2's test
    mode). Defaults: Table 2 where PyMARL2 uses its shared settings, else ``riit.yaml``
    (:data:`caid_algo.actor_critic.defaults.RIIT_DEFAULTS`). See docs/baselines/riit.md.

    :param env: see :class:`~caid_algo.common.base.BaseMARLAlgorithm`.
    :param learning_rate: the actor's Adam step size.
    :param critic_lr: the critic's and mixer's Adam step size.
    :param buffer_size: replay capacity, in episodes.
    :param batch_size: latest episodes of the on-policy update.
    :param off_batch_size: episodes of the off-policy critic update.
    :param learning_starts: episodes stored before the first update (>= both batch sizes).
    :param gamma: discount.
    :param td_lambda: lambda of the on-policy critic targets.
    :param target_update_interval: episodes between hard copies of the critic and mixer.
    :param max_grad_norm: gradient-norm clip (of the critic and of the actor, each).
    :param entropy_coef: weight of the normalised entropy bonus.
    :param train_every_episodes: finished episodes per update (default ``n_envs``, as PyMARL2).
    :param n_envs: episodes collected in parallel.
    :param obs_agent_id: append the one-hot agent index to the actor's and the critic's inputs.
    :param policy_kwargs: network sizes: ``rnn_hidden_dim``, ``mixing_embed_dim``, ``hypernet_embed``,
        ``critic_hidden_dim``.
    :param tensorboard_log: folder for tensorboard logs, or None.
    :param verbose: 0 silent, 1 prints the logger's table.
    :param seed: seed of torch, the buffer, the action draws and the env resets.
    :param device: see :class:`~caid_algo.common.base.BaseMARLAlgorithm`.
    :param _dims: network sizes when ``env`` is None (used by :meth:`load`).
    """

    def __init__(
        self,
        env: EnvLike | None,
        learning_rate: float = TABLE2.learning_rate,
        critic_lr: float = RIIT_DEFAULTS.critic_lr,
        buffer_size: int = TABLE2.buffer_size,
        batch_size: int = RIIT_DEFAULTS.batch_size,
        off_batch_size: int = RIIT_DEFAULTS.off_batch_size,
        learning_starts: int = RIIT_DEFAULTS.learning_starts,
        gamma: float = TABLE2.gamma,
        td_lambda: float = RIIT_DEFAULTS.td_lambda,
        target_update_interval: int = TABLE2.target_update_interval,
        max_grad_norm: float = TABLE2.max_grad_norm,
        entropy_coef: float = RIIT_DEFAULTS.entropy_coef,
        train_every_episodes: int | None = None,
        n_envs: int = TABLE2.n_envs,
        obs_agent_id: bool | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: str | torch.device = "auto",
        _dims: JointDims | None = None,
    ) -> None:
        hparams = check_hparams({
            "learning_rate": learning_rate, "critic_lr": critic_lr, "buffer_size": buffer_size,
            "batch_size": batch_size, "off_batch_size": off_batch_size, "learning_starts": learning_starts,
            "gamma": gamma, "td_lambda": td_lambda, "target_update_interval": target_update_interval,
            "max_grad_norm": max_grad_norm, "entropy_coef": entropy_coef, "train_every_episodes": train_every_episodes,
            "n_envs": n_envs, "obs_agent_id": obs_agent_id, "policy_kwargs": policy_kwargs,
            "tensorboard_log": tensorboard_log, "verbose": verbose, "seed": seed,
        })  # fmt: skip
        hparams["critic_lr"] = check_real("critic_lr", critic_lr, low=0, low_open=True)
        for name in ("off_batch_size", "learning_starts"):
            hparams[name] = check_int(name, hparams[name], low=1)
        for name in ("batch_size", "off_batch_size"):
            if hparams[name] > hparams["learning_starts"]:
                raise ValueError(
                    f"{name} {hparams[name]} exceeds learning_starts {hparams['learning_starts']} (the episodes "
                    "stored before the first update)"
                )
        if hparams["learning_starts"] > hparams["buffer_size"]:
            starts, size = hparams["learning_starts"], hparams["buffer_size"]
            raise ValueError(f"learning_starts {starts} exceeds buffer_size {size}")
        hparams["entropy_coef"] = check_real("entropy_coef", entropy_coef, low=0)
        hparams["policy_kwargs"] = check_sizes(policy_kwargs, RIIT_SIZES)
        super().__init__(env, hparams, device, _dims)
        self.replay_buffer = EpisodeReplayBuffer(self.buffer_size, self.seed)

    # ------------------------------------------------------------------ model
    def _setup_model(self) -> None:
        d, pk = self.dims, self.policy_kwargs
        hidden = pk.get("rnn_hidden_dim", TABLE2.rnn_hidden_dim)
        self.agent = RNNAgent(input_dim(d.obs_dim, d.n_actions, d.n_agents, self.obs_agent_id), d.n_actions, hidden)
        critic_hidden = pk.get("critic_hidden_dim", RIIT_DEFAULTS.critic_hidden_dim)
        self.critic = AgentCritic(d.obs_dim, d.n_agents, d.n_actions, critic_hidden, self.obs_agent_id)
        mix_kwargs = {k: pk[k] for k in ("mixing_embed_dim", "hypernet_embed") if k in pk}
        self.mixer = QMixer(d.n_agents, d.state_dim, **mix_kwargs)
        self.online = nn.ModuleDict({"agent": self.agent, "critic": self.critic, "mixer": self.mixer}).to(self.device)
        # target copies of the critic side only (PyMARL2 also copies the actor, and never uses the copy)
        self.target = copy.deepcopy(nn.ModuleDict({"critic": self.critic, "mixer": self.mixer}))
        self.target.requires_grad_(False)
        self._critic_params = [*self.critic.parameters(), *self.mixer.parameters()]
        # one Adam, a group each: a group whose gradients are None is left alone, so each step moves only its side
        self.optimizer = torch.optim.Adam(
            [{"params": list(self.agent.parameters()), "lr": self.learning_rate},
             {"params": self._critic_params, "lr": self.critic_lr}],
            eps=RIIT_DEFAULTS.adam_eps,
        )  # fmt: skip

    def _policy(
        self, obs: torch.Tensor, action_mask: torch.Tensor, hidden: torch.Tensor, last: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        inputs = build_inputs(obs, last, self.dims.n_actions, self.obs_agent_id)  # [B, n, in]
        logits, hidden = self.agent(inputs, hidden)
        return masked_softmax(logits, action_mask), hidden

    # ------------------------------------------------------------------ learner
    def train(self, episodes: list[Episode]) -> dict[str, float]:
        """Store the episodes just played; once ``learning_starts`` are stored, an off-policy critic step, then
        an on-policy critic and actor step; copy the targets every ``target_update_interval`` episodes.
        """
        for ep in episodes:
            self.replay_buffer.add(ep)
        if len(self.replay_buffer) < self.learning_starts:
            return {}
        off = self.replay_buffer.sample(self.off_batch_size, self.device)
        with torch.no_grad():
            off_probs = masked_softmax(self._logits(off), off.action_mask)
        off_loss, _ = self._critic_step(off, off_probs, 0.0)
        on = latest_episodes(self.replay_buffer, self.batch_size, self.device)
        log_probs = masked_log_softmax(self._logits(on), on.action_mask)  # [B, T + 1, n, A]
        critic_loss, critic_stats = self._critic_step(on, log_probs.detach().exp(), self.td_lambda)
        actor_stats = self._actor_step(on, log_probs[:, :-1])
        self.n_updates += 1
        if self.n_episodes - self._last_target_episode >= self.target_update_interval:
            self._last_target_episode = self.n_episodes
            self.target.load_state_dict(self._critic_state())
        return {"critic_loss": critic_loss, "off_critic_loss": off_loss, **critic_stats, **actor_stats}

    def _critic_state(self) -> dict[str, torch.Tensor]:
        """The online critic's and mixer's parameters, named as in :attr:`target`."""
        return {k: v for k, v in self.online.state_dict().items() if not k.startswith("agent.")}

    def _logits(self, batch: EpisodeBatch) -> torch.Tensor:
        return unroll(self.agent, batch, self.dims.n_actions, self.obs_agent_id)  # [B, T + 1, n, A]

    def _check_finite(self, what: str, loss: torch.Tensor) -> None:
        if not torch.isfinite(loss):
            raise FloatingPointError(
                f"non-finite {what} loss {loss.item()} at update {self.n_updates}: lower learning_rate/critic_lr or "
                "check the env's rewards and observations for inf/nan"
            )

    def _critic_step(
        self, batch: EpisodeBatch, probs: torch.Tensor, td_lambda: float
    ) -> tuple[float, dict[str, float]]:
        """One critic step towards TD(``td_lambda``) targets of the target critic.

        The target critic scores each next observation at the action taken there; at an
        episode's final observation, where no action was taken, at the policy's probabilities
        (``probs`` ``[B, T + 1, n, A]``, detached).
        """
        taken = nn.functional.one_hot(batch.actions, self.dims.n_actions).float()  # [B, T, n, A]
        with torch.no_grad():
            filled = torch.cat([batch.mask, torch.zeros_like(batch.mask[:, :1])], dim=1)  # [B, T + 1, 1]
            next_actions = torch.cat([taken, torch.zeros_like(taken[:, :1])], dim=1)  # [B, T + 1, n, A]
            next_actions = torch.where(filled[..., None] > 0, next_actions, probs)
            target_tot = self.target["mixer"](self.target["critic"](batch.obs, next_actions), batch.state)
        q_taken = self.mixer(self.critic(batch.obs[:, :-1], taken), batch.state[:, :-1])  # [B, T, 1]
        loss, stats = riit_critic_loss(q_taken, target_tot, batch, self.gamma, td_lambda)
        self._check_finite("critic", loss)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(self._critic_params, self.max_grad_norm)
        self.optimizer.step()
        return loss.item(), stats

    def _actor_step(self, batch: EpisodeBatch, log_probs: torch.Tensor) -> dict[str, float]:
        """One actor step through the (just updated) critic at the policies' probabilities ``[B, T, n, A]``."""
        q_pi = self.mixer(self.critic(batch.obs[:, :-1], log_probs.exp()), batch.state[:, :-1])  # [B, T, 1]
        loss, stats = riit_actor_loss(q_pi, log_probs, batch.mask, self.entropy_coef)
        self._check_finite("actor", loss)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        for p in self._critic_params:  # the actor's loss reaches the critic too; only the actor moves
            p.grad = None
        grad_norm = nn.utils.clip_grad_norm_(list(self.agent.parameters()), self.max_grad_norm)
        self.optimizer.step()
        return {"actor_loss": loss.item(), "actor_grad_norm": float(grad_norm), **stats}
