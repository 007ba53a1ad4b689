"""``ValueDecomposition``: the SB3-shaped base of QMIX, VDN, QPLEX and CAID.

It owns env wrapping, the agent network, the mixer and their target copies, the episode
buffer, epsilon-greedy collection, the TD(lambda) learner with double Q, SB3's logger and
callbacks, ``predict``, ``evaluate``, ``save`` and ``load``. Subclasses choose the mixer
(:attr:`mixer_class`) and may transform the agents' Q-values and the mixer's state
(:meth:`ValueDecomposition._regulate`), which is where CAID plugs in.
"""

from __future__ import annotations

import copy
import os
import sys
import time
from collections import deque
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import VectorEnv
from numpy.typing import NDArray
from pettingzoo import ParallelEnv
from stable_baselines3.common import utils
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback, ProgressBarCallback
from stable_baselines3.common.logger import Logger
from torch import nn

from caid_algo.common.agent import RNNAgent, build_inputs, input_dim
from caid_algo.common.buffer import EpisodeBatch, EpisodeReplayBuffer
from caid_algo.common.checks import check_bool, check_device, check_int, check_optional_int, check_path
from caid_algo.common.defaults import TABLE2
from caid_algo.common.files import atomic_write
from caid_algo.common.hparams import check_hparams
from caid_algo.common.inputs import observation_batch, recurrent_state
from caid_algo.common.persistence import load_model, save_model
from caid_algo.common.replay_file import read_buffer, write_buffer
from caid_algo.common.rng_state import env_rng_states, set_env_rng_states
from caid_algo.common.runner import EnvLike, EpisodeRunner, JointDims, check_joint_spaces, make_vector_env
from caid_algo.common.targets import td_lambda_targets
from caid_algo.common.task_info import describe_env

__all__ = ["ValueDecomposition", "env_rng_states", "set_env_rng_states", "unroll"]

SelfVD = TypeVar("SelfVD", bound="ValueDecomposition")
RecurrentState = tuple[NDArray[np.float32], NDArray[np.int64]]


def unroll(agent: RNNAgent, batch: EpisodeBatch, n_actions: int, agent_id: bool) -> torch.Tensor:
    """Run the shared agent over whole episodes.

    :return: Q-values ``[B, T + 1, n, A]``.
    """
    b, t1, n, _ = batch.obs.shape
    first = torch.full((b, 1, n), -1, dtype=torch.long, device=batch.obs.device)
    last_actions = torch.cat([first, batch.actions], dim=1)  # [B, T + 1, n]
    inputs = build_inputs(batch.obs, last_actions, n_actions, agent_id)  # [B, T + 1, n, in]
    hidden = agent.init_hidden(b, n)
    qs = []
    for t in range(t1):
        q, hidden = agent(inputs[:, t], hidden)
        qs.append(q)
    return torch.stack(qs, dim=1)  # [B, T + 1, n, A]


class ValueDecomposition:
    """Value decomposition with a shared GRU agent, trained on TD(lambda) with double Q (PyMARL2's ``nq_learner``).

    Defaults are the CAID paper's Table 2 (:data:`caid_algo.common.defaults.TABLE2`).

    :param env: a Gymnasium id, a PettingZoo ParallelEnv (``n_envs=1``), a factory returning a
        ParallelEnv, a joint-view ``gymnasium.Env`` (``n_envs=1``) or a vector env of joint views.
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
    :param device: ``"auto"`` (CUDA where present), ``"cpu"``, ``"cuda"``.
    :param _dims: network sizes when ``env`` is None (used by :meth:`load`).
    """

    mixer_class: ClassVar[type[nn.Module]]
    default_obs_agent_id: ClassVar[bool] = True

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
        self.hparams: dict[str, Any] = check_hparams({
            "learning_rate": learning_rate, "buffer_size": buffer_size, "batch_size": batch_size, "gamma": gamma,
            "td_lambda": td_lambda, "target_update_interval": target_update_interval, "max_grad_norm": max_grad_norm,
            "exploration_initial_eps": exploration_initial_eps, "exploration_final_eps": exploration_final_eps,
            "exploration_steps": exploration_steps, "train_every_episodes": train_every_episodes, "n_envs": n_envs,
            "obs_agent_id": obs_agent_id, "policy_kwargs": policy_kwargs, "tensorboard_log": tensorboard_log,
            "verbose": verbose, "seed": seed,
        })  # fmt: skip
        device = check_device("device", device)
        self.hparams.update(self._extra_hparams())
        for k, v in self.hparams.items():
            setattr(self, k, v)
        self.obs_agent_id = self.default_obs_agent_id if self.obs_agent_id is None else self.obs_agent_id
        self.train_every_episodes = self.train_every_episodes or self.n_envs
        self.policy_kwargs = dict(self.policy_kwargs or {})
        self.device = utils.get_device(device)
        if self.seed is not None:
            utils.set_random_seed(self.seed)
        self.rng = np.random.default_rng(self.seed)
        self.env: VectorEnv | None = None
        self._env_source = env if isinstance(env, str) else None  # evaluate() builds fresh copies from an id
        self.env_description: dict[str, Any] | None = None  # the task and context settings, saved with the model
        if env is not None:
            self.env = make_vector_env(env, self.n_envs)
            self.n_envs = self.env.num_envs
            self.dims = check_joint_spaces(self.env)
            self.env_description = describe_env(self.env, env)
        elif _dims is not None:
            self.dims = _dims
        else:
            raise ValueError("env is None: pass an env (only load() builds a model without one)")
        self.num_timesteps, self.n_episodes, self.n_updates, self._last_target_episode = 0, 0, 0, 0
        self._episodes_since_train = 0
        self._resume: dict[str, Any] | None = None  # what load() restored for an exact resume
        self._logger: Logger | None = None
        self.ep_info_buffer: deque[dict[str, Any]] = deque(maxlen=100)
        self.replay_buffer = EpisodeReplayBuffer(self.buffer_size, self.seed)
        self.runner: EpisodeRunner | None = None
        self._setup_model()

    # ------------------------------------------------------------------ model
    def _extra_hparams(self) -> dict[str, Any]:
        """Subclass hook: more constructor arguments to save."""
        return {}

    def _mixer_state_dim(self) -> int:
        return self.dims.state_dim

    def _setup_model(self) -> None:
        d, pk = self.dims, self.policy_kwargs
        hidden = pk.get("rnn_hidden_dim", TABLE2.rnn_hidden_dim)
        self.agent = RNNAgent(input_dim(d.obs_dim, d.n_actions, d.n_agents, self.obs_agent_id), d.n_actions, hidden)
        mix_kwargs = {k: pk[k] for k in ("mixing_embed_dim", "hypernet_embed") if k in pk}
        if getattr(self.mixer_class, "needs_actions", False):
            mix_kwargs["n_actions"] = d.n_actions
        self.mixer = self.mixer_class(d.n_agents, self._mixer_state_dim(), **mix_kwargs)
        self.extra_modules = self._build_extra_modules()
        self.online = nn.ModuleDict({"agent": self.agent, "mixer": self.mixer, **self.extra_modules}).to(self.device)
        self.target = copy.deepcopy(self.online)
        self.target.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=self.learning_rate)

    def _build_extra_modules(self) -> dict[str, nn.Module]:
        """Subclass hook: more trained modules (they get target copies)."""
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
        """One gradient step on a sampled batch of episodes (TD(lambda), double Q).

        :return: the logged statistics.
        :raises FloatingPointError: on a non-finite loss (the parameters are left untouched).
        """
        batch = self.replay_buffer.sample(self.batch_size, self.device)
        n_actions, mask = self.dims.n_actions, batch.mask
        # agent Q-values over every observation, online and target: [B, T + 1, n, A]
        qs = unroll(self.agent, batch, n_actions, self.obs_agent_id)
        with torch.no_grad():
            target_qs = unroll(self.target["agent"], batch, n_actions, self.obs_agent_id)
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
        if not torch.isfinite(loss):
            raise FloatingPointError(
                f"non-finite TD loss {loss.item()} at update {self.n_updates}: lower learning_rate or check the "
                "env's rewards and observations for inf/nan"
            )
        self.optimizer.zero_grad()
        loss.backward()
        grad_norm = nn.utils.clip_grad_norm_(self.online.parameters(), self.max_grad_norm)
        self.optimizer.step()
        self.n_updates += 1
        n_mask = mask.sum()
        return {
            "loss": loss.item(),
            "grad_norm": float(grad_norm),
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
        inputs = build_inputs(o, last, self.dims.n_actions, self.obs_agent_id)  # [B, n, in]
        q, hidden = self.agent(inputs, hidden)
        q = q.masked_fill(torch.as_tensor(avail == 0, device=self.device), -torch.inf)
        actions = q.argmax(-1).cpu().numpy()  # [B, n]
        if epsilon > 0:
            random_actions = (self.rng.random(avail.shape) * avail).argmax(-1)  # uniform over allowed: [B, n]
            explore = self.rng.random(actions.shape) < epsilon
            actions = np.where(explore, random_actions, actions)
        return actions.astype(np.int64), hidden

    def predict(
        self,
        observation: dict[str, NDArray[Any]],
        state: RecurrentState | None = None,
        episode_start: NDArray[np.bool_] | None = None,
        deterministic: bool = False,
    ) -> tuple[NDArray[np.int64], RecurrentState]:
        """Joint actions from the agents' own observations (plus their recurrent state).

        :param observation: a joint observation (``obs`` ``[n, o]``, ``action_mask`` ``[n, A]``) or a batch of them.
        :param state: ``(hidden [B, n, H], last_actions [B, n])`` from the previous call, or None at the start.
        :param episode_start: ``[B]`` True where an episode starts (its state is reset).
        :param deterministic: greedy actions; otherwise epsilon-greedy at the current exploration rate.
        :return: actions (``[n]`` or ``[B, n]``) and the next recurrent state.
        :raises TypeError, ValueError: for an observation of the wrong width or dimensions, NaN or infinite
            observations, a mask of the wrong shape or one that allows an agent no action, a state that
            does not fit (:mod:`caid_algo.common.inputs`).
        """
        deterministic = check_bool("deterministic", deterministic)
        obs, single = observation_batch(observation, self.dims)
        b, n = obs["obs"].shape[:2]
        hidden_np, last_np, starts = recurrent_state(state, episode_start, b, self.dims, self.agent.hidden_dim)
        if hidden_np is None or last_np is None:
            hidden, last = self.agent.init_hidden(b, n), torch.full((b, n), -1, dtype=torch.long)
        else:
            hidden = torch.as_tensor(hidden_np, dtype=torch.float32, device=self.device)
            last = torch.as_tensor(last_np, dtype=torch.long)
        if starts is not None:
            start = torch.as_tensor(starts, device=self.device)
            hidden = hidden.masked_fill(start[:, None, None], 0.0)
            last = last.masked_fill(start[:, None].cpu(), -1)
        actions, hidden = self._act(obs, hidden, last.to(self.device), 0.0 if deterministic else self.exploration_rate)
        next_state = (hidden.cpu().numpy(), actions.copy())
        return (actions[0] if single else actions), next_state

    def evaluate(self, n_episodes: int = 10, env: EnvLike | None = None, seed: int | None = None) -> dict[str, float]:
        """Greedy episodes on ``env``, else on a fresh copy of a training env given by id, else on the training env.

        Evaluating on the training env itself interrupts its episodes: the next :meth:`learn` restarts them.
        An env passed here is reset but not closed (evaluate closes only the copies it builds from an id or
        a factory), so one evaluation env can serve many calls.

        :param n_episodes: episodes to average over, an integer >= 1.
        :param env: where to evaluate (any form the constructor takes).
        :param seed: reset seed of the evaluation env.
        :return: ``return_mean`` and the mean of every scalar metric the env reports in ``info["cmarl_episode"]``.
        """
        n_episodes = check_int("n_episodes", n_episodes, low=1)
        seed = check_optional_int("seed", seed, low=0)
        source = env if env is not None else self._env_source
        if source is not None:
            venv = make_vector_env(source, 1 if isinstance(source, ParallelEnv | gym.Env) else self.n_envs)
        elif self.env is not None:
            venv = self.env
            self.runner = None
        else:
            raise ValueError("this model has no env: pass env= to evaluate")
        if check_joint_spaces(venv) != self.dims:
            raise ValueError(f"env spaces {check_joint_spaces(venv)} do not match the model's {self.dims}")
        runner = EpisodeRunner(venv)
        obs = runner.reset(seed=seed)
        b, n = venv.num_envs, self.dims.n_agents
        hidden, last = self.agent.init_hidden(b, n), torch.full((b, n), -1, dtype=torch.long, device=self.device)
        returns: list[float] = []
        stats: list[dict[str, Any]] = []
        while len(returns) < n_episodes:
            start = torch.as_tensor(runner.episode_start, device=self.device)
            hidden, last = hidden.masked_fill(start[:, None, None], 0.0), last.masked_fill(start[:, None], -1)
            actions, hidden = self._act(obs, hidden, last, 0.0)
            last = torch.as_tensor(actions, device=self.device)
            done, infos = runner.step(actions)
            obs = runner.obs
            returns += [float(e.rewards.sum()) for e in done]
            stats += infos
        # close only what evaluate built itself (from an id or a factory); an env the caller passed stays theirs
        passed_in = isinstance(source, VectorEnv | ParallelEnv | gym.Env)
        if venv is not self.env and not passed_in:
            venv.close()
        out = {"return_mean": float(np.mean(returns[:n_episodes]))}
        for k in stats[0] if stats else {}:
            vals = [float(s[k]) for s in stats[:n_episodes] if k in s and np.isscalar(s[k])]
            if vals and k != "return":
                out[f"{k}_mean"] = float(np.mean(vals))
        return out

    # ------------------------------------------------------------------ learn
    @property
    def logger(self) -> Logger:
        """SB3's logger (configured by :meth:`learn`)."""
        if self._logger is None:
            self._logger = utils.configure_logger(self.verbose, None, "", True)
        return self._logger

    def set_logger(self, logger: Logger) -> None:
        """Use this logger instead of the one ``learn`` configures."""
        self._logger, self._custom_logger = logger, True

    def get_env(self) -> VectorEnv | None:
        """:return: the vector env of joint views (SB3 callbacks read it)."""
        return self.env

    def get_vec_normalize_env(self) -> None:
        """SB3 callbacks ask for it; there is none."""
        return None

    def _init_callback(self, callback: Any, progress_bar: bool) -> BaseCallback:
        if isinstance(callback, list):
            callback = CallbackList(callback)
        if not isinstance(callback, BaseCallback):
            callback = ConvertCallback(callback)
        if progress_bar:
            callback = CallbackList([callback, ProgressBarCallback()])
        callback.init_callback(self)
        return callback

    def learn(
        self: SelfVD,
        total_timesteps: int,
        callback: BaseCallback | list[BaseCallback] | Callable[..., bool] | None = None,
        log_interval: int = 100,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfVD:
        """Collect and train for ``total_timesteps`` env steps (all envs together).

        With one env (``n_envs=1``) the episode in progress at ``total_timesteps`` is played to its
        end, as PyMARL's runner collects whole episodes: ``num_timesteps`` may then exceed the
        total by less than one episode (its L + 1 steps, the NEXT_STEP reset step included), and
        a :meth:`save` after ``learn`` falls at an episode boundary, from which training resumes
        exactly (an env whose episodes never end needs a time limit). With several envs ``learn``
        stops at the total (their episodes are not aligned).

        :param total_timesteps: env steps to collect, an integer >= 0.
        :param callback: SB3 callback(s); one returning False stops training.
        :param log_interval: episodes between logger dumps (0: never).
        :param tb_log_name: tensorboard run name (default: the class name).
        :param reset_num_timesteps: restart the step counter (and the logger's run).
        :param progress_bar: show SB3's tqdm/rich progress bar.
        :return: self.
        :raises TypeError, ValueError: for a bad argument (``learn(-100)``, ``learn(1e5)``, ``learn(nan)``),
            before anything changes.
        """
        total_timesteps = check_int("total_timesteps", total_timesteps, low=0)
        log_interval = check_int("log_interval", log_interval, low=0)
        if tb_log_name is not None and not isinstance(tb_log_name, str):
            raise TypeError(f"tb_log_name must be None or a str, got {tb_log_name!r}")
        reset_num_timesteps = check_bool("reset_num_timesteps", reset_num_timesteps)
        progress_bar = check_bool("progress_bar", progress_bar)
        if self.env is None:
            raise ValueError("this model has no env: load(path, env=...) to train it")
        if reset_num_timesteps:
            self.num_timesteps, self.n_episodes, self._last_target_episode = 0, 0, 0
        else:
            total_timesteps += self.num_timesteps
        if not getattr(self, "_custom_logger", False):
            name = tb_log_name or type(self).__name__
            self._logger = utils.configure_logger(self.verbose, self.tensorboard_log, name, reset_num_timesteps)
        self._start_time, self._start_steps = time.time_ns(), self.num_timesteps
        callback = self._init_callback(callback, progress_bar)
        callback.on_training_start(locals(), globals())
        if self.runner is None:
            self.runner = EpisodeRunner(self.env)
            b, n = self.env.num_envs, self.dims.n_agents
            resume, self._resume = self._resume, None
            if resume is not None and resume["at_boundary"] and resume["n_envs"] == b and not reset_num_timesteps:
                self._resume_at_boundary(resume)
            else:
                self.runner.reset(seed=self.seed)
            self._hidden = self.agent.init_hidden(b, n)
            self._last = torch.full((b, n), -1, dtype=torch.long, device=self.device)
        callback.on_rollout_start()
        stepped = stopped = False
        while self.num_timesteps < total_timesteps:
            stepped = True
            if not self._collect_step(callback, log_interval):
                stopped = True
                break
        # one env: finish the episode in progress (as PyMARL's runner, which collects whole episodes), so that
        # learn ends at an episode boundary, where save/load resumes exactly; num_timesteps overshoots by < L + 1
        if stepped and not stopped and self.env.num_envs == 1:
            while not self.runner._resetting.all():
                if not self._collect_step(callback, log_interval):
                    break
        callback.on_rollout_end()
        callback.on_training_end()
        return self

    def _resume_at_boundary(self, resume: dict[str, Any]) -> None:
        """Continue a run saved when every env had just finished an episode, as if it had never stopped.

        The unbroken run's next step is the NEXT_STEP autoreset: its actions are drawn (and
        ignored) and the env resets without a seed, drawing from its own generators. Here the
        env's generators get their saved states back, the exploration draws of that step are
        made, the step is counted, and the env is reset without a seed.
        """
        set_env_rng_states(self.env, resume["env_rngs"])
        b, n, a = self.env.num_envs, self.dims.n_agents, self.dims.n_actions
        if self.exploration_rate > 0:  # the draws _act makes
            self.rng.random((b, n, a))
            self.rng.random((b, n))
        self.num_timesteps += b
        self.runner.reset(seed=None)

    def _collect_step(self, callback: BaseCallback, log_interval: int) -> bool:
        runner = self.runner
        start = torch.as_tensor(runner.episode_start, device=self.device)
        self._hidden = self._hidden.masked_fill(start[:, None, None], 0.0)
        self._last = self._last.masked_fill(start[:, None], -1)
        actions, self._hidden = self._act(runner.obs, self._hidden, self._last, self.exploration_rate)
        self._last = torch.as_tensor(actions, device=self.device)
        episodes, infos = runner.step(actions)
        self.num_timesteps += runner.num_envs
        for ep, info in zip(episodes, infos):
            self.replay_buffer.add(ep)
            self.ep_info_buffer.append({"r": float(ep.rewards.sum()), "l": len(ep.rewards), **info})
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
                for k, v in self.train().items():
                    self.logger.record_mean(f"train/{k}", v)
                self.logger.record("train/n_updates", self.n_updates, exclude="tensorboard")
            if self.n_episodes - self._last_target_episode >= self.target_update_interval:
                self._last_target_episode = self.n_episodes
                self._update_target()
            if log_interval and self.n_episodes % log_interval == 0:
                self._dump_logs()
        return True

    def _dump_logs(self) -> None:
        lg = self.logger
        elapsed = max((time.time_ns() - self._start_time) / 1e9, sys.float_info.epsilon)
        infos = list(self.ep_info_buffer)
        if infos:
            lg.record("rollout/ep_rew_mean", float(np.mean([i["r"] for i in infos])))
            lg.record("rollout/ep_len_mean", float(np.mean([i["l"] for i in infos])))
            for k in infos[-1]:
                if k in ("r", "l", "return", "length"):
                    continue
                vals = [float(i[k]) for i in infos if k in i and np.isscalar(i[k])]
                if vals:
                    lg.record(f"rollout/{k}_mean", float(np.mean(vals)))
        lg.record("rollout/exploration_rate", self.exploration_rate)
        lg.record("time/episodes", self.n_episodes, exclude="tensorboard")
        lg.record("time/fps", int((self.num_timesteps - self._start_steps) / elapsed))
        lg.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        lg.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        lg.dump(step=self.num_timesteps)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str) -> None:
        """Write one zip of data only (:mod:`caid_algo.common.model_file`): parameters, target copies, optimiser,
        counters, hyperparameters, the task and its context settings, versions and RNG states.

        The write is atomic (a temporary file beside ``path``, synced, then renamed): a save
        interrupted at any point, ``KeyboardInterrupt`` included, leaves the previous file intact.
        With ``n_envs=1`` a save after :meth:`learn` (which then ends on the step that finishes an
        episode) resumes exactly: :meth:`load`, :meth:`load_replay_buffer` and
        ``learn(..., reset_num_timesteps=False)`` continue as if training had never stopped. A save
        in the middle of an episode (a callback stopped ``learn``; several envs) resumes with a
        freshly seeded reset instead.

        :param path: the file; ``.zip`` is appended when missing.
        :raises TypeError, ValueError: if ``path`` is not a file path (None, empty).
        """
        path = check_path("path", path)
        save_model(self, path if path.endswith(".zip") else path + ".zip")

    @classmethod
    def load(
        cls: type[SelfVD],
        path: str,
        env: EnvLike | None = None,
        device: str | torch.device = "auto",
        *,
        n_envs: int | None = None,
        allow_other_task: bool = False,
    ) -> SelfVD:
        """Rebuild a model saved by :meth:`save`; ``env`` is needed only to train or evaluate.

        Nothing in the file is unpickled, and a file that fails any check changes nothing (the
        global generators included).

        :param path: the file (``.zip`` is appended when no file has the name as given).
        :param env: any form the constructor takes, with the saved spaces.
        :param device: where the networks go.
        :param n_envs: episodes collected in parallel, if not the saved number; a single env instance (a
            ParallelEnv or a joint-view ``gymnasium.Env``) gets 1 without asking. The saved training cadence
            (``train_every_episodes``) is kept.
        :param allow_other_task: load onto an env whose task (Gymnasium id or env name) differs from the saved
            one, with a warning, instead of refusing. Other context settings that differ
            (``context_distribution``, ``max_cycles``, ...) only warn: evaluating out of distribution is normal.
        :raises FileNotFoundError: if there is no file.
        :raises caid_algo.common.files.ModelFileError: (a ``ValueError``) if the file is damaged, of an older
            format, of another algorithm (the message says which ``load`` to use) or inconsistent.
        :raises ValueError: if ``env``'s spaces differ from the saved ones, or its task does (see above).
        """
        path = check_path("path", path)
        if not path.endswith(".zip") and not os.path.isfile(path):
            path += ".zip"
        return load_model(cls, path, env, check_device("device", device), n_envs, allow_other_task)

    def save_replay_buffer(self, path: str) -> None:
        """Write the replay buffer's episodes, ring position and sampling generator as plain arrays, atomically.

        The format: :mod:`caid_algo.common.replay_file` (``numpy.load(path, allow_pickle=False)`` reads it).
        """
        path = check_path("path", path)
        atomic_write(path, lambda f: write_buffer(f, self.replay_buffer, self.dims))

    def load_replay_buffer(self, path: str) -> None:
        """Restore what :meth:`save_replay_buffer` wrote; a file that fails any check leaves the buffer as it was.

        :raises FileNotFoundError: if there is no file.
        :raises caid_algo.common.files.ModelFileError: if it is damaged, of another format, or does not fit
            this model (spaces, ``buffer_size``).
        """
        read_buffer(check_path("path", path), self.replay_buffer, self.dims)
