"""``VMIX``: the value-decomposition actor-critic of Su, Adams and Beling (AAAI 2021), as PyMARL2 runs it."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from caid_algo.actor_critic.defaults import VMIX_DEFAULTS, VMIX_SIZES
from caid_algo.actor_critic.learner import vmix_loss
from caid_algo.actor_critic.networks import PolicyValueAgent
from caid_algo.common.agent import build_inputs, input_dim
from caid_algo.common.buffer import Episode, stack_episodes
from caid_algo.common.categorical import masked_log_softmax, masked_softmax
from caid_algo.common.checks import check_choice, check_real
from caid_algo.common.defaults import TABLE2
from caid_algo.common.hparams import check_hparams, check_sizes
from caid_algo.common.off_policy import unroll
from caid_algo.common.on_policy import OnPolicyAlgorithm
from caid_algo.common.runner import EnvLike, JointDims
from caid_algo.mixers import QMixer


class VMIX(OnPolicyAlgorithm):
    """VMIX (Su, Adams and Beling, AAAI 2021, arxiv.org/abs/2007.12306): an on-policy actor-critic whose
    critic mixes the agents' values monotonically, ``V_tot = QMIX-mixer(V_1..V_n; s)``.

    One shared GRU agent with two heads gives each agent's policy ``pi_i`` (masked softmax) and
    value ``V_i``; the QMIX mixer over the state mixes the ``V_i`` into ``V_tot``. Each update
    takes the ``train_every_episodes`` episodes just played (PyMARL2: 8 envs, ``buffer_size`` =
    ``batch_size`` = 8) and minimises :func:`caid_algo.actor_critic.learner.vmix_loss` with one
    optimiser over agent and mixer. Collection samples each agent's action from ``pi_i`` mixed with
    a uniform choice over its allowed actions (annealed weight, PyMARL2's ``multinomial`` selector);
    :meth:`evaluate` takes the most probable allowed action (PyMARL2's test mode). Defaults: Table 2
    where PyMARL2 uses its shared settings, else ``vmix.yaml``
    (:data:`caid_algo.actor_critic.defaults.VMIX_DEFAULTS`). See docs/baselines/vmix.md.

    :param env: see :class:`~caid_algo.common.base.BaseMARLAlgorithm`.
    :param learning_rate: the optimiser's step size.
    :param gamma: discount.
    :param td_lambda: lambda of the TD(lambda) returns.
    :param vf_coef: weight of the value loss.
    :param ent_coef: weight of the entropy bonus.
    :param max_grad_norm: gradient-norm clip.
    :param exploration_initial_eps: weight of the uniform choice at the start.
    :param exploration_final_eps: weight after the anneal.
    :param exploration_steps: env steps of the linear anneal.
    :param optimizer: ``"rmsprop"`` (``vmix.yaml``) or ``"adam"`` (Table 2's optimiser).
    :param train_every_episodes: episodes per update (default ``n_envs``, as PyMARL2).
    :param n_envs: episodes collected in parallel.
    :param obs_agent_id: append the one-hot agent index to the agent input.
    :param policy_kwargs: network sizes: ``rnn_hidden_dim``, ``mixing_embed_dim``, ``hypernet_embed``.
    :param tensorboard_log: folder for tensorboard logs, or None.
    :param verbose: 0 silent, 1 prints the logger's table.
    :param seed: seed of torch, the action draws and the env resets.
    :param device: see :class:`~caid_algo.common.base.BaseMARLAlgorithm`.
    :param _dims: network sizes when ``env`` is None (used by :meth:`load`).
    """

    def __init__(
        self,
        env: EnvLike | None,
        learning_rate: float = TABLE2.learning_rate,
        gamma: float = TABLE2.gamma,
        td_lambda: float = VMIX_DEFAULTS.td_lambda,
        vf_coef: float = VMIX_DEFAULTS.vf_coef,
        ent_coef: float = VMIX_DEFAULTS.ent_coef,
        max_grad_norm: float = TABLE2.max_grad_norm,
        exploration_initial_eps: float = VMIX_DEFAULTS.exploration_initial_eps,
        exploration_final_eps: float = VMIX_DEFAULTS.exploration_final_eps,
        exploration_steps: int = VMIX_DEFAULTS.exploration_steps,
        optimizer: str = VMIX_DEFAULTS.optimizer,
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
            "learning_rate": learning_rate, "gamma": gamma, "td_lambda": td_lambda, "vf_coef": vf_coef,
            "ent_coef": ent_coef, "max_grad_norm": max_grad_norm, "exploration_initial_eps": exploration_initial_eps,
            "exploration_final_eps": exploration_final_eps, "exploration_steps": exploration_steps,
            "optimizer": optimizer, "train_every_episodes": train_every_episodes, "n_envs": n_envs,
            "obs_agent_id": obs_agent_id, "policy_kwargs": policy_kwargs, "tensorboard_log": tensorboard_log,
            "verbose": verbose, "seed": seed,
        })  # fmt: skip
        for name in ("vf_coef", "ent_coef"):
            hparams[name] = check_real(name, hparams[name], low=0)
        hparams["optimizer"] = check_choice("optimizer", optimizer, ("rmsprop", "adam"))
        hparams["policy_kwargs"] = check_sizes(policy_kwargs, VMIX_SIZES)
        super().__init__(env, hparams, device, _dims)

    # ------------------------------------------------------------------ model
    def _setup_model(self) -> None:
        d, pk = self.dims, self.policy_kwargs
        hidden = pk.get("rnn_hidden_dim", TABLE2.rnn_hidden_dim)
        self.agent = PolicyValueAgent(
            input_dim(d.obs_dim, d.n_actions, d.n_agents, self.obs_agent_id), d.n_actions, hidden
        )
        mix_kwargs = {k: pk[k] for k in ("mixing_embed_dim", "hypernet_embed") if k in pk}
        self.mixer = QMixer(d.n_agents, d.state_dim, **mix_kwargs)
        self.online = nn.ModuleDict({"agent": self.agent, "mixer": self.mixer}).to(self.device)
        # no target networks: the critic bootstraps from itself (PyMARL2's learner copies the agent and never uses it)
        self.target = nn.ModuleDict()
        if self.optimizer_name == "adam":
            self.optimizer = torch.optim.Adam(self.online.parameters(), lr=self.learning_rate)
        else:
            self.optimizer = torch.optim.RMSprop(self.online.parameters(), lr=self.learning_rate)

    @property
    def optimizer_name(self) -> str:
        """The optimiser's kind (the ``optimizer`` argument; ``self.optimizer`` is the optimiser itself)."""
        return self.hparams["optimizer"]

    @property
    def exploration_rate(self) -> float:
        """The weight of the uniform choice: linear from initial to final over ``exploration_steps``."""
        frac = min(1.0, self.num_timesteps / max(self.exploration_steps, 1))
        return self.exploration_initial_eps + frac * (self.exploration_final_eps - self.exploration_initial_eps)

    def _policy(
        self, obs: torch.Tensor, action_mask: torch.Tensor, hidden: torch.Tensor, last: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        inputs = build_inputs(obs, last, self.dims.n_actions, self.obs_agent_id)  # [B, n, in]
        out, hidden = self.agent(inputs, hidden)  # [B, n, A + 1]
        return masked_softmax(out[..., :-1], action_mask), hidden

    # ------------------------------------------------------------------ learner
    def train(self, episodes: list[Episode]) -> dict[str, float]:
        """One gradient step on the episodes just played (:func:`~caid_algo.actor_critic.learner.vmix_loss`)."""
        batch = stack_episodes(episodes, self.device)
        a = self.dims.n_actions
        out = unroll(self.agent, batch, a, self.obs_agent_id)  # [B, T + 1, n, A + 1]
        log_probs = masked_log_softmax(out[..., :a], batch.action_mask)  # [B, T + 1, n, A]
        v_tot = self.mixer(out[..., a], batch.state)  # [B, T + 1, 1]
        loss, stats = vmix_loss(log_probs, v_tot, batch, self.gamma, self.td_lambda, self.vf_coef, self.ent_coef)
        if not torch.isfinite(loss):
            raise FloatingPointError(
                f"non-finite actor-critic loss {loss.item()} at update {self.n_updates}: lower learning_rate or "
                "check the env's rewards and observations for inf/nan"
            )
        self.optimizer.zero_grad()
        loss.backward()
        grad_norm = nn.utils.clip_grad_norm_(self.online.parameters(), self.max_grad_norm)
        self.optimizer.step()
        self.n_updates += 1
        return {"loss": loss.item(), "grad_norm": float(grad_norm), **stats}
