"""``ValueDecomposition``: the SB3-shaped base of QMIX, VDN, QPLEX and CAID.

It owns env wrapping, the agent network, the mixer and their target copies, the episode
buffer, epsilon-greedy collection, the TD(lambda) learner with double Q, SB3's logger and
callbacks, ``predict``, ``evaluate``, ``save`` and ``load``. Subclasses choose the mixer
(:attr:`mixer_class`) and may transform the agents' Q-values and the mixer's state
(:meth:`ValueDecomposition._regulate`), which is where CAID plugs in.
"""

from __future__ import annotations

import copy
import io
import json
import pickle
import random
import sys
import time
import zipfile
from collections import deque
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from gymnasium.vector import VectorEnv
from numpy.typing import NDArray
from pettingzoo import ParallelEnv
from stable_baselines3.common import utils
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback, ProgressBarCallback
from stable_baselines3.common.logger import Logger
from torch import nn

import caid_algo
from caid_algo.common.agent import RNNAgent, build_inputs, input_dim
from caid_algo.common.buffer import EpisodeBatch, EpisodeReplayBuffer
from caid_algo.common.defaults import TABLE2
from caid_algo.common.runner import EnvLike, EpisodeRunner, JointDims, check_joint_spaces, make_vector_env
from caid_algo.common.targets import td_lambda_targets

SelfVD = TypeVar("SelfVD", bound="ValueDecomposition")
RecurrentState = tuple[NDArray[np.float32], NDArray[np.int64]]


def _rng_slots(venv: Any) -> list[tuple[str, Any, str, int | None]]:
    """Where the numpy generators an env draws from live: ``(path, owner, attribute, list index)``.

    Follows ``envs`` (a ``SyncVectorEnv``), ``env`` (wrappers, ``JointAgentEnv``) and
    ``engine`` (the cmarl core, whose ``rngs`` hold one generator per batched env), and takes
    ``np_random`` / ``_np_random`` / ``rng`` / ``rngs`` from each object's own attributes (a
    gymnasium ``np_random`` property is not triggered; an unset ``_np_random`` is a slot too).
    """
    slots: list[tuple[str, Any, str, int | None]] = []
    seen: set[int] = set()

    def visit(obj: Any, path: str) -> None:
        if id(obj) in seen or not hasattr(obj, "__dict__"):
            return
        seen.add(id(obj))
        attrs = vars(obj)
        for name in ("np_random", "_np_random", "rng", "rngs"):
            value = attrs.get(name, False)
            if isinstance(value, list):
                slots.extend((f"{path}.{name}[{i}]", obj, name, i) for i, v in enumerate(value)
                             if isinstance(v, np.random.Generator))  # fmt: skip
            elif isinstance(value, np.random.Generator) or (value is None and name.endswith("np_random")):
                slots.append((f"{path}.{name}", obj, name, None))
        for name in ("envs", "env", "engine", "vector_env"):
            child = attrs.get(name)
            for i, c in enumerate(child) if isinstance(child, list | tuple) else [(None, child)]:
                if c is not None:
                    visit(c, f"{path}.{name}" + ("" if i is None else f"[{i}]"))

    visit(venv, "env")
    return slots


def env_rng_states(venv: Any) -> dict[str, dict[str, Any]]:
    """The bit-generator states of every generator of :func:`_rng_slots` that is set."""
    out = {}
    for path, owner, name, i in _rng_slots(venv):
        g = getattr(owner, name) if i is None else getattr(owner, name)[i]
        if isinstance(g, np.random.Generator):
            out[path] = g.bit_generator.state
    return out


def set_env_rng_states(venv: Any, states: dict[str, dict[str, Any]]) -> None:
    """Give the env's generators the states :func:`env_rng_states` took (unset ones are created)."""
    for path, owner, name, i in _rng_slots(venv):
        if path not in states:
            continue
        g = getattr(owner, name) if i is None else getattr(owner, name)[i]
        if not isinstance(g, np.random.Generator):
            g = np.random.Generator(getattr(np.random, states[path]["bit_generator"])())
            setattr(owner, name, g)
        g.bit_generator.state = states[path]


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
        if batch_size > buffer_size:
            raise ValueError(f"batch_size {batch_size} exceeds buffer_size {buffer_size}")
        for name, value in (("gamma", gamma), ("td_lambda", td_lambda)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value}")
        self.hparams: dict[str, Any] = {
            "learning_rate": learning_rate, "buffer_size": buffer_size, "batch_size": batch_size, "gamma": gamma,
            "td_lambda": td_lambda, "target_update_interval": target_update_interval, "max_grad_norm": max_grad_norm,
            "exploration_initial_eps": exploration_initial_eps, "exploration_final_eps": exploration_final_eps,
            "exploration_steps": exploration_steps, "train_every_episodes": train_every_episodes, "n_envs": n_envs,
            "obs_agent_id": obs_agent_id, "policy_kwargs": policy_kwargs, "tensorboard_log": tensorboard_log,
            "verbose": verbose, "seed": seed,
        }  # fmt: skip
        self.hparams.update(self._extra_hparams())
        for k, v in self.hparams.items():
            setattr(self, k, v)
        self.obs_agent_id = self.default_obs_agent_id if obs_agent_id is None else obs_agent_id
        self.train_every_episodes = train_every_episodes or n_envs
        self.policy_kwargs = dict(policy_kwargs or {})
        self.device = utils.get_device(device)
        if seed is not None:
            utils.set_random_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.env: VectorEnv | None = None
        self._env_source = env if isinstance(env, str) else None  # evaluate() builds fresh copies from an id
        if env is not None:
            self.env = make_vector_env(env, n_envs)
            self.n_envs = self.env.num_envs
            self.dims = check_joint_spaces(self.env)
        elif _dims is not None:
            self.dims = _dims
        else:
            raise ValueError("env is None: pass an env (only load() builds a model without one)")
        self.num_timesteps, self.n_episodes, self.n_updates, self._last_target_episode = 0, 0, 0, 0
        self._episodes_since_train = 0
        self._resume: dict[str, Any] | None = None  # what load() restored for an exact resume
        self._logger: Logger | None = None
        self.ep_info_buffer: deque[dict[str, Any]] = deque(maxlen=100)
        self.replay_buffer = EpisodeReplayBuffer(buffer_size, seed)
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
        """
        single = np.asarray(observation["obs"]).ndim == 2
        obs = {k: np.asarray(observation[k])[None] if single else np.asarray(observation[k]) for k in ("obs",)}
        mask = observation.get("action_mask")
        shape = obs["obs"].shape[:2] + (self.dims.n_actions,)
        obs["action_mask"] = np.ones(shape, np.int8) if mask is None else np.asarray(mask).reshape(shape)
        b, n = shape[:2]
        if state is None:
            hidden, last = self.agent.init_hidden(b, n), torch.full((b, n), -1, dtype=torch.long)
        else:
            hidden, last = torch.as_tensor(state[0], device=self.device), torch.as_tensor(state[1])
        if episode_start is not None:
            start = torch.as_tensor(np.asarray(episode_start, bool).reshape(b), device=self.device)
            hidden = hidden.masked_fill(start[:, None, None], 0.0)
            last = last.masked_fill(start[:, None].cpu(), -1)
        actions, hidden = self._act(obs, hidden, last.to(self.device), 0.0 if deterministic else self.exploration_rate)
        next_state = (hidden.cpu().numpy(), actions.copy())
        return (actions[0] if single else actions), next_state

    def evaluate(self, n_episodes: int = 10, env: EnvLike | None = None, seed: int | None = None) -> dict[str, float]:
        """Greedy episodes on ``env``, else on a fresh copy of a training env given by id, else on the training env.

        Evaluating on the training env itself interrupts its episodes: the next :meth:`learn` restarts them.

        :param n_episodes: episodes to average over.
        :param env: where to evaluate (any form the constructor takes).
        :param seed: reset seed of the evaluation env.
        :return: ``return_mean`` and the mean of every scalar metric the env reports in ``info["episode"]``.
        """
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
        if venv is not self.env:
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

        :param callback: SB3 callback(s); one returning False stops training.
        :param log_interval: episodes between logger dumps.
        :param tb_log_name: tensorboard run name (default: the class name).
        :param reset_num_timesteps: restart the step counter (and the logger's run).
        :param progress_bar: show SB3's tqdm/rich progress bar.
        :return: self.
        """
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
            if resume is not None and resume["at_boundary"] and not reset_num_timesteps:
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
        """Write one zip: parameters, target copies, optimiser, counters, hyperparameters, versions and RNG states.

        With ``n_envs=1`` a save after :meth:`learn` (which then ends on the step that finishes an
        episode) resumes exactly: :meth:`load`, :meth:`load_replay_buffer` and
        ``learn(..., reset_num_timesteps=False)`` continue as if training had never stopped. A save
        in the middle of an episode (a callback stopped ``learn``; several envs) resumes with a
        freshly seeded reset instead.
        """
        path = str(path)
        if not path.endswith(".zip"):
            path += ".zip"
        data = {
            "class": type(self).__name__, "hparams": self.hparams, "dims": self.dims.__dict__,
            "counters": {"num_timesteps": self.num_timesteps, "n_episodes": self.n_episodes,
                         "n_updates": self.n_updates, "last_target_episode": self._last_target_episode,
                         "episodes_since_train": self._episodes_since_train},
            "versions": {"caid_algo": caid_algo.__version__, "torch": torch.__version__,
                         "stable_baselines3": stable_baselines3.__version__, "numpy": np.__version__},
        }  # fmt: skip
        params = io.BytesIO()
        state = {"online": self.online.state_dict(), "target": self.target.state_dict()}
        torch.save({**state, "optimizer": self.optimizer.state_dict()}, params)
        runner = self.runner
        resume = {
            "torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate(),
            "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
            "rng": self.rng.bit_generator.state,
            "at_boundary": runner is not None and bool(runner._resetting.all()),
            "env_rngs": env_rng_states(self.env) if self.env is not None else {},
        }  # fmt: skip
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr("data.json", json.dumps(data, indent=2, default=str))
            zf.writestr("parameters.pt", params.getvalue())
            zf.writestr("resume.pkl", pickle.dumps(resume))

    @classmethod
    def load(cls: type[SelfVD], path: str, env: EnvLike | None = None, device: str | torch.device = "auto") -> SelfVD:
        """Rebuild a model saved by :meth:`save`; ``env`` is needed only to train or evaluate.

        :raises ValueError: if the file holds another algorithm or ``env``'s spaces differ from the saved ones.
        """
        path = str(path)
        if not path.endswith(".zip") and not zipfile.is_zipfile(path):
            path += ".zip"
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data.json"))
            params = torch.load(io.BytesIO(zf.read("parameters.pt")), map_location="cpu", weights_only=True)
            resume = pickle.loads(zf.read("resume.pkl")) if "resume.pkl" in zf.namelist() else None
        if data["class"] != cls.__name__:
            raise ValueError(f"{path} holds a {data['class']} model, not {cls.__name__}; use {data['class']}.load")
        dims = JointDims(**data["dims"])
        model = cls(env, device=device, _dims=dims, **data["hparams"])
        if model.dims != dims:
            raise ValueError(f"env spaces {model.dims} do not match the saved model's {dims}")
        model.online.load_state_dict(params["online"])
        model.target.load_state_dict(params["target"])
        model.optimizer.load_state_dict(params["optimizer"])
        c = data["counters"]
        model.num_timesteps, model.n_episodes, model.n_updates = c["num_timesteps"], c["n_episodes"], c["n_updates"]
        model._last_target_episode = c["last_target_episode"]
        model._episodes_since_train = c.get("episodes_since_train", 0)
        if resume is not None:
            torch.set_rng_state(resume["torch"])
            np.random.set_state(resume["numpy"])
            random.setstate(resume["python"])
            if resume["cuda"] is not None and torch.cuda.is_available():
                torch.cuda.set_rng_state_all(resume["cuda"])
            model.rng.bit_generator.state = resume["rng"]
            model._resume = resume
        return model

    def save_replay_buffer(self, path: str) -> None:
        """Pickle the replay buffer's episodes and sampling generator."""
        with open(path, "wb") as f:
            pickle.dump({"episodes": self.replay_buffer.episodes, "pos": self.replay_buffer.pos,
                         "rng": self.replay_buffer.rng.bit_generator.state}, f)  # fmt: skip

    def load_replay_buffer(self, path: str) -> None:
        """Restore what :meth:`save_replay_buffer` wrote."""
        with open(path, "rb") as f:
            data = pickle.load(f)
        self.replay_buffer.episodes, self.replay_buffer.pos = data["episodes"], data["pos"]
        self.replay_buffer.rng.bit_generator.state = data["rng"]
