"""``ValueDecomposition``: the off-policy loop of QMIX, VDN, QPLEX, CAID, CW/OW-QMIX, COLA, ROMA and RODE.

SB3's ``OffPolicyAlgorithm``. On :class:`~caid_algo.common.base.BaseMARLAlgorithm` it adds the
agent network, the mixer and their target copies, the episode replay buffer, epsilon-greedy
collection, the TD(lambda) learner with double Q, hard target updates, the replay buffer's
files and the exact resume at an episode boundary. Subclasses choose the mixer
(:attr:`mixer_class`) and plug in through hooks, each a no-op or the QMIX behaviour by default:
``_regulate`` (the agents' Q-values and the mixer's state: CAID), ``_build_extra_modules``
(more trained modules with target copies), ``_build_agent`` and ``_agent_inputs`` (another agent
or extra inputs: COLA, ROMA, RODE), ``_loss`` (another loss: Weighted QMIX, ROMA, RODE) and
``_after_step`` (an extra update after the optimiser step: COLA).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from functools import partial
from typing import Any, ClassVar

import numpy as np
import torch
from numpy.typing import NDArray
from stable_baselines3.common.callbacks import BaseCallback
from torch import nn

from caid_algo.common.agent import RNNAgent, build_inputs, input_dim
from caid_algo.common.base import BaseMARLAlgorithm
from caid_algo.common.buffer import EpisodeBatch, EpisodeReplayBuffer
from caid_algo.common.defaults import TABLE2
from caid_algo.common.hparams import check_hparams, check_policy_kwargs
from caid_algo.common.replay_file import ReplayBufferFiles
from caid_algo.common.runner import EnvLike, JointDims
from caid_algo.common.targets import td_lambda_targets

__all__ = ["ValueDecomposition", "unroll"]


def unroll(
    agent: RNNAgent,
    batch: EpisodeBatch,
    n_actions: int,
    agent_id: bool,
    build: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
) -> torch.Tensor:
    """Run the shared agent over whole episodes.

    :param build: the agent input from the observations ``[B, T + 1, n, o]`` and last actions ``[B, T + 1, n]``
        (default: :func:`~caid_algo.common.agent.build_inputs`).
    :return: Q-values ``[B, T + 1, n, A]``.
    """
    b, _, n, _ = batch.obs.shape
    first = torch.full((b, 1, n), -1, dtype=torch.long, device=batch.obs.device)
    last_actions = torch.cat([first, batch.actions], dim=1)  # [B, T + 1, n]
    if build is None:
        inputs = build_inputs(batch.obs, last_actions, n_actions, agent_id)  # [B, T + 1, n, in]
    else:
        inputs = build(batch.obs, last_actions)  # [B, T + 1, n, in]
    hidden = agent.init_hidden(b, n)
    qs = []
    # one unbind rather than T + 1 slices: where the inputs carry a gradient (ROMA's), each slice's backward
    # would allocate a zero gradient of the whole input
    for x in inputs.unbind(1):
        q, hidden = agent(x, hidden)
        qs.append(q)
    return torch.stack(qs, dim=1)  # [B, T + 1, n, A]


class ValueDecomposition(ReplayBufferFiles, BaseMARLAlgorithm):
    """Value decomposition with a shared GRU agent, trained on TD(lambda) with double Q (PyMARL2's ``nq_learner``).

    Defaults are the CAID paper's Table 2 (:data:`caid_algo.common.defaults.TABLE2`).

    With one env (``n_envs=1``) :meth:`learn` plays the episode in progress at ``total_timesteps`` to
    its end, as PyMARL's runner collects whole episodes: ``num_timesteps`` may then exceed the
    total by less than one episode (its L + 1 steps, the NEXT_STEP reset step included), and
    a :meth:`save` after ``learn`` falls at an episode boundary, from which training resumes
    exactly (an env whose episodes never end needs a time limit). With several envs ``learn``
    stops at the total (their episodes are not aligned).

    :param env: see :class:`~caid_algo.common.base.BaseMARLAlgorithm`.
    :param learning_rate: Adam step size.
    :param buffer_size: replay capacity, in episodes.
    :param batch_size: episodes per gradient step.
    :param gamma: discount.
    :param td_lambda: lambda of the TD(lambda) target.
    :param target_update_interval: episodes between hard target copies.
    :param max_grad_norm: gradient-norm clip.
    :param exploration_initial_eps: epsilon at the start.
    :param exploration_final_eps: epsilon after the anneal.
    :param exploration_steps: env steps of the linear anneal.
    :param train_every_episodes: finished episodes per gradient step (default ``n_envs``, as PyMARL2).
    :param n_envs: episodes collected in parallel.
    :param obs_agent_id: append the one-hot agent index to the agent input.
    :param policy_kwargs: network sizes: ``rnn_hidden_dim``, ``mixing_embed_dim``, ``hypernet_embed`` (and CAID's).
    :param tensorboard_log: folder for tensorboard logs, or None.
    :param verbose: 0 silent, 1 prints the logger's table.
    :param seed: seed of torch, the buffer, exploration and the env resets.
    :param device: see :class:`~caid_algo.common.base.BaseMARLAlgorithm`.
    :param _dims: network sizes when ``env`` is None (used by :meth:`load`).
    """

    mixer_class: ClassVar[type[nn.Module]]

    def __init__(
        self,
        env: EnvLike | None,
        learning_rate: float = TABLE2.learning_rate,
        buffer_size: int = TABLE2.buffer_size,
        batch_size: int = TABLE2.batch_size,
        gamma: float = TABLE2.gamma,
        td_lambda: float = TABLE2.td_lambda,
        target_update_interval: int = TABLE2.target_update_interval,
        max_grad_norm: float = TABLE2.max_grad_norm,
        exploration_initial_eps: float = TABLE2.exploration_initial_eps,
        exploration_final_eps: float = TABLE2.exploration_final_eps,
        exploration_steps: int = TABLE2.exploration_steps,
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
        # every argument is checked before anything is built: names the argument, the value and what was expected
        hparams = check_hparams({
            "learning_rate": learning_rate, "buffer_size": buffer_size, "batch_size": batch_size, "gamma": gamma,
            "td_lambda": td_lambda, "target_update_interval": target_update_interval, "max_grad_norm": max_grad_norm,
            "exploration_initial_eps": exploration_initial_eps, "exploration_final_eps": exploration_final_eps,
            "exploration_steps": exploration_steps, "train_every_episodes": train_every_episodes, "n_envs": n_envs,
            "obs_agent_id": obs_agent_id, "policy_kwargs": policy_kwargs, "tensorboard_log": tensorboard_log,
            "verbose": verbose, "seed": seed,
        })  # fmt: skip
        if hparams["batch_size"] > hparams["buffer_size"]:
            raise ValueError(f"batch_size {hparams['batch_size']} exceeds buffer_size {hparams['buffer_size']}")
        hparams["policy_kwargs"] = check_policy_kwargs(policy_kwargs)
        super().__init__(env, hparams, device, _dims)
        # the n_envs asked for, not the env's count (a single env instance runs 1)
        self.train_every_episodes = self.train_every_episodes or self.hparams["n_envs"]
        self._last_target_episode, self._episodes_since_train = 0, 0
        self.replay_buffer = EpisodeReplayBuffer(self.buffer_size, self.seed)
        self._check_policy_kwargs_read()
        self._setup_model()

    # ------------------------------------------------------------------ model
    def _policy_kwargs_read(self) -> set[str]:
        """The ``policy_kwargs`` keys this model reads: the agent's width and its mixer's (subclasses add theirs)."""
        return {"rnn_hidden_dim", *self.mixer_class.size_keys}

    def _check_policy_kwargs_read(self) -> None:
        """A size the model would not read is an error, not a silent no-op (VDN has no mixing width to set)."""
        read = self._policy_kwargs_read()
        unread = sorted(set(self.policy_kwargs) - read)
        if unread:
            raise ValueError(
                f"policy_kwargs has key(s) {unread} that {self._configuration()} does not read; it reads {sorted(read)}"
            )

    def _configuration(self) -> str:
        """How error messages name this model (CAID adds its mixer and modes)."""
        return type(self).__name__

    def _mixer_state_dim(self) -> int:
        return self.dims.state_dim

    def _setup_model(self) -> None:
        d, pk = self.dims, self.policy_kwargs
        hidden = pk.get("rnn_hidden_dim", TABLE2.rnn_hidden_dim)
        self.agent = self._build_agent(input_dim(d.obs_dim, d.n_actions, d.n_agents, self.obs_agent_id), hidden)
        mix_kwargs = {k: pk[k] for k in ("mixing_embed_dim", "hypernet_embed") if k in pk}
        if getattr(self.mixer_class, "needs_actions", False):
            mix_kwargs["n_actions"] = d.n_actions
        self.mixer = self.mixer_class(d.n_agents, self._mixer_state_dim(), **mix_kwargs)
        self.extra_modules = self._build_extra_modules()
        self.online = nn.ModuleDict({"agent": self.agent, "mixer": self.mixer, **self.extra_modules}).to(self.device)
        self.target = copy.deepcopy(self.online)
        self.target.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=self.learning_rate)

    def _build_agent(self, base_input_dim: int, hidden_dim: int) -> RNNAgent:
        """Subclass hook: the shared agent network; ``base_input_dim`` is :func:`~caid_algo.common.agent.input_dim`."""
        return RNNAgent(base_input_dim, self.dims.n_actions, hidden_dim)

    def _build_extra_modules(self) -> dict[str, nn.Module]:
        """Subclass hook: more trained modules (they get target copies)."""
        return {}

    def _agent_inputs(self, obs: torch.Tensor, last_actions: torch.Tensor, modules: nn.ModuleDict) -> torch.Tensor:
        """Subclass hook: the agent input from each agent's own observation and last action (decentralised).

        :param obs: ``[..., n, o]``. :param last_actions: ``[..., n]`` long (-1: none yet).
        :param modules: the networks of the pass (``self.online`` when acting, or ``self.target``).
        :return: ``[..., n, in]`` (default: :func:`~caid_algo.common.agent.build_inputs`).
        """
        return build_inputs(obs, last_actions, self.dims.n_actions, self.obs_agent_id)

    def _after_step(self, batch: EpisodeBatch) -> dict[str, float]:
        """Subclass hook: more training on the same batch after the TD step (COLA's contrastive step).

        :return: statistics to log beside the TD step's.
        """
        return {}

    def _regulate(
        self, qs: torch.Tensor, batch: EpisodeBatch, modules: nn.ModuleDict
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Subclass hook: transform the agents' Q-values and the mixer's state.

        :param qs: ``[B, T + 1, n, A]``.
        :return: the Q-values the mixer sees ``[B, T + 1, n, A]`` and its state ``[B, T + 1, d]``.
        """
        return qs, batch.state

    # ------------------------------------------------------------------ learner
    @property
    def exploration_rate(self) -> float:
        """Epsilon at the current step: linear from initial to final over ``exploration_steps``."""
        frac = min(1.0, self.num_timesteps / max(self.exploration_steps, 1))
        return self.exploration_initial_eps + frac * (self.exploration_final_eps - self.exploration_initial_eps)

    def train(self) -> dict[str, float]:
        """One gradient step on a sampled batch of episodes, on the loss of :meth:`_loss`.

        :return: the logged statistics.
        :raises FloatingPointError: on a non-finite loss (the parameters are left untouched).
        """
        batch = self.replay_buffer.sample(self.batch_size, self.device)
        loss, stats = self._loss(batch)
        if not torch.isfinite(loss):
            raise FloatingPointError(
                f"non-finite TD loss {loss.item()} at update {self.n_updates}: lower learning_rate or check the "
                "env's rewards and observations for inf/nan"
            )
        self.optimizer.zero_grad()
        loss.backward()
        grad_norm = nn.utils.clip_grad_norm_(self.online.parameters(), self.max_grad_norm)
        self.optimizer.step()
        extra = self._after_step(batch)
        self.n_updates += 1
        return {"loss": loss.item(), "grad_norm": float(grad_norm), **stats, **extra}

    def _loss(self, batch: EpisodeBatch) -> tuple[torch.Tensor, dict[str, float]]:
        """The TD(lambda) loss with double Q on ``batch`` (subclass hook: an algorithm with its own loss).

        :return: the loss to minimise and the statistics to log beside ``loss`` and ``grad_norm``.
        """
        n_actions, mask = self.dims.n_actions, batch.mask
        # agent Q-values over every observation, online and target: [B, T + 1, n, A]
        online_inputs, target_inputs = (partial(self._agent_inputs, modules=m) for m in (self.online, self.target))
        qs = unroll(self.agent, batch, n_actions, self.obs_agent_id, online_inputs)
        with torch.no_grad():
            target_qs = unroll(self.target["agent"], batch, n_actions, self.obs_agent_id, target_inputs)
        qs_hat, state_hat = self._regulate(qs, batch, self.online)
        with torch.no_grad():
            target_qs_hat, target_state_hat = self._regulate(target_qs, batch, self.target)
        # Q_tot of the actions taken: [B, T, 1]
        chosen = qs_hat[:, :-1].gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)  # [B, T, n]
        q_tot = self.mixer(chosen, state_hat[:, :-1], **self._mixer_extras(qs_hat, batch))
        # double Q: online argmax over allowed actions, evaluated by the target networks: [B, T + 1, 1]
        greedy = qs.detach().masked_fill(batch.action_mask == 0, -torch.inf).argmax(-1, keepdim=True)
        target_max = target_qs_hat.gather(-1, greedy).squeeze(-1)  # [B, T + 1, n]
        with torch.no_grad():
            target_tot = self.target["mixer"](target_max, target_state_hat)
        # TD(lambda) target (truncations bootstrap, terminations do not): [B, T, 1]
        targets = td_lambda_targets(batch.rewards, batch.terminated, mask, target_tot, self.gamma, self.td_lambda)
        # masked squared TD error (Eq. 7)
        td_error = (q_tot - targets) * mask
        loss = 0.5 * td_error.pow(2).sum() / mask.sum()
        n_mask = mask.sum()
        return loss, {
            "td_error_abs": (td_error.abs().sum() / n_mask).item(),
            "q_taken_mean": ((q_tot * mask).sum() / n_mask).item(),
            "target_mean": ((targets * mask).sum() / n_mask).item(),
        }

    def _mixer_extras(self, qs_hat: torch.Tensor, batch: EpisodeBatch) -> dict[str, torch.Tensor]:
        """What a mixer that reads the joint action (QPLEX) needs for the actions taken."""
        if not getattr(self.mixer, "needs_actions", False):
            return {}
        masked = qs_hat[:, :-1].detach().masked_fill(batch.action_mask[:, :-1] == 0, -torch.inf)  # [B, T, n, A]
        actions_onehot = nn.functional.one_hot(batch.actions, self.dims.n_actions).float()  # [B, T, n, A]
        return {"actions_onehot": actions_onehot, "max_qs": masked.max(dim=-1).values}  # max_qs: [B, T, n]

    def _update_target(self) -> None:
        self.target.load_state_dict(self.online.state_dict())

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def _act(
        self, obs: dict[str, NDArray[Any]], hidden: torch.Tensor, last: torch.Tensor, epsilon: float
    ) -> tuple[NDArray[np.int64], torch.Tensor]:
        """Epsilon-greedy joint actions over the masks from raw agent Q-values (decentralised).

        :param obs: batched joint observation (``obs`` ``[B, n, o]``, ``action_mask`` ``[B, n, A]``).
        :return: actions ``[B, n]`` and the new hidden state ``[B, n, H]``.
        """
        o = torch.as_tensor(obs["obs"], dtype=torch.float32, device=self.device)
        avail = np.asarray(obs["action_mask"])
        inputs = self._agent_inputs(o, last, self.online)  # [B, n, in]
        q, hidden = self.agent(inputs, hidden)
        q = q.masked_fill(torch.as_tensor(avail == 0, device=self.device), -torch.inf)
        actions = q.argmax(-1).cpu().numpy()  # [B, n]
        if epsilon > 0:
            random_actions = (self.rng.random(avail.shape) * avail).argmax(-1)  # uniform over allowed: [B, n]
            explore = self.rng.random(actions.shape) < epsilon
            actions = np.where(explore, random_actions, actions)
        return actions.astype(np.int64), hidden

    # ------------------------------------------------------------------ learn
    def _run(self, total_timesteps: int, callback: BaseCallback, log_interval: int, reset_num_timesteps: bool) -> None:
        """Collect and train until ``total_timesteps``, then, with one env, to the end of the episode in progress.

        See the class docstring for where ``learn`` stops and how a save after it resumes.
        """
        self._start_collection(reset_num_timesteps)
        callback.on_rollout_start()
        # one env: finish the episode in progress (as PyMARL's runner, which collects whole episodes), so that
        # learn ends at an episode boundary, where save/load resumes exactly; num_timesteps overshoots by < L + 1
        if self._collect_until(total_timesteps, callback, log_interval) and self.env.num_envs == 1:
            while not self.runner._resetting.all():
                if not self._collect_step(callback, log_interval):
                    break
        callback.on_rollout_end()

    def _skip_step_draws(self, n_envs: int) -> None:
        if self.exploration_rate > 0:  # the draws _act makes
            self.rng.random((n_envs, self.dims.n_agents, self.dims.n_actions))
            self.rng.random((n_envs, self.dims.n_agents))

    def _collect_step(self, callback: BaseCallback, log_interval: int) -> bool:
        actions, episodes, infos = self._step_envs()
        for ep in episodes:
            self.replay_buffer.add(ep)
        callback.update_locals(locals())
        if not callback.on_step():
            return False
        for _ in episodes:
            self.n_episodes += 1
            self._episodes_since_train += 1
            if self._episodes_since_train >= self.train_every_episodes and self.replay_buffer.can_sample(
                self.batch_size
            ):
                self._episodes_since_train = 0
                self._record_train(self.train())
            if self.n_episodes - self._last_target_episode >= self.target_update_interval:
                self._last_target_episode = self.n_episodes
                self._update_target()
            if log_interval and self.n_episodes % log_interval == 0:
                self._dump_logs()
        return True

    def _reset_counters(self) -> None:
        super()._reset_counters()
        self._last_target_episode = 0

    def _loop_counters(self) -> dict[str, int]:
        """The episode count at the last target copy and the episodes finished since the last gradient step."""
        return {"last_target_episode": self._last_target_episode, "episodes_since_train": self._episodes_since_train}

    def _set_loop_counters(self, counters: dict[str, int]) -> None:
        self._last_target_episode = counters["last_target_episode"]
        self._episodes_since_train = counters["episodes_since_train"]
