"""``BaseMARLAlgorithm``: what every ``caid_algo`` algorithm shares, whatever its loop (SB3's ``BaseAlgorithm``).

It owns env wrapping (the joint dims, the task description), the device, seeding and the
model's generator, SB3's logger and callbacks, the episode statistics, the collection step both
loops share (the runner, the agents' recurrent state, the exact resume), ``predict``,
``evaluate``, ``save`` and ``load``. A subclass builds its networks in :meth:`_setup_model`,
acts in :meth:`_act` and trains in :meth:`_run`, the loop of :meth:`learn`: the off-policy value-decomposition loop is
:class:`caid_algo.common.off_policy.ValueDecomposition`, the on-policy one
:class:`caid_algo.common.on_policy.OnPolicyAlgorithm`; this module knows neither.
"""

from __future__ import annotations

import os
import sys
import time
from abc import ABC, abstractmethod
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

from caid_algo.common.agent import RNNAgent
from caid_algo.common.buffer import Episode
from caid_algo.common.checks import (
    check_bool,
    check_callback,
    check_device,
    check_int,
    check_optional_int,
    check_path,
)
from caid_algo.common.inputs import observation_batch, recurrent_state
from caid_algo.common.model_file import load_model, save_model
from caid_algo.common.rng_state import env_rng_states, set_env_rng_states
from caid_algo.common.runner import EnvLike, EpisodeRunner, JointDims, check_joint_spaces, make_vector_env
from caid_algo.common.task_info import describe_env

__all__ = ["BaseMARLAlgorithm", "env_rng_states", "set_env_rng_states"]

SelfAlgo = TypeVar("SelfAlgo", bound="BaseMARLAlgorithm")
RecurrentState = tuple[NDArray[np.float32], NDArray[np.int64]]


class BaseMARLAlgorithm(ABC):
    """The algorithm-independent part of a shared-agent MARL algorithm on a vector env of joint views.

    A subclass checks its own constructor arguments (:func:`caid_algo.common.hparams.check_hparams`),
    passes them here, then builds its buffers and calls :meth:`_setup_model`, which must set
    ``self.agent`` (a recurrent agent: ``init_hidden``, ``hidden_dim``), ``self.online``, ``self.target``
    and ``self.optimizer`` (what :meth:`save` writes).

    :param env: a Gymnasium id, a PettingZoo ParallelEnv (``n_envs=1``), a factory returning a
        ParallelEnv, a joint-view ``gymnasium.Env`` (``n_envs=1``) or a vector env of joint views.
    :param hparams: the subclass's checked constructor arguments, saved with the model; they become
        attributes, and must hold ``n_envs``, ``obs_agent_id``, ``policy_kwargs``, ``tensorboard_log``,
        ``verbose`` and ``seed``.
    :param device: ``"auto"`` (CUDA where present), ``"cpu"``, ``"cuda"``.
    :param _dims: network sizes when ``env`` is None (used by :meth:`load`).
    """

    default_obs_agent_id: ClassVar[bool] = True

    def __init__(
        self,
        env: EnvLike | None,
        hparams: dict[str, Any],
        device: str | torch.device = "auto",
        _dims: JointDims | None = None,
    ) -> None:
        device = check_device("device", device)
        self.hparams: dict[str, Any] = hparams
        self.hparams.update(self._extra_hparams())
        for k, v in self.hparams.items():
            setattr(self, k, v)
        self.obs_agent_id = self.default_obs_agent_id if self.obs_agent_id is None else self.obs_agent_id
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
        self.num_timesteps, self.n_episodes, self.n_updates = 0, 0, 0
        self._resume: dict[str, Any] | None = None  # what load() restored for an exact resume
        self._logger: Logger | None = None
        self.ep_info_buffer: deque[dict[str, Any]] = deque(maxlen=100)
        self.runner: EpisodeRunner | None = None
        self.agent: RNNAgent

    # ------------------------------------------------------------------ hooks
    def _extra_hparams(self) -> dict[str, Any]:
        """Subclass hook: more constructor arguments to save."""
        return {}

    @classmethod
    def _hparams_from_file(cls, hparams: dict[str, Any], dims: JointDims, format_version: int) -> dict[str, Any]:
        """Subclass hook: the constructor arguments of a file of an older format, as this version reads them."""
        return hparams

    @abstractmethod
    def _setup_model(self) -> None:
        """Build the networks, their target copies and the optimiser (see the class docstring)."""

    @property
    @abstractmethod
    def exploration_rate(self) -> float:
        """The exploration :meth:`predict` passes to :meth:`_act` when not deterministic."""

    @abstractmethod
    def _act(
        self, obs: dict[str, NDArray[Any]], hidden: torch.Tensor, last: torch.Tensor, epsilon: float
    ) -> tuple[NDArray[np.int64], torch.Tensor]:
        """Joint actions over the masks from the agents' own inputs (decentralised); ``epsilon=0`` is greedy.

        :param obs: batched joint observation (``obs`` ``[B, n, o]``, ``action_mask`` ``[B, n, A]``).
        :param hidden: the agents' recurrent state ``[B, n, H]``.
        :param last: the last actions ``[B, n]`` (-1 at an episode's start).
        :return: actions ``[B, n]`` and the new hidden state ``[B, n, H]``.
        """

    @abstractmethod
    def _run(self, total_timesteps: int, callback: BaseCallback, log_interval: int, reset_num_timesteps: bool) -> None:
        """The algorithm's loop, called by :meth:`learn`: collect and train until ``num_timesteps`` reaches
        ``total_timesteps`` (absolute) or a callback returns False; ``callback`` has started training.
        """

    # ------------------------------------------------------------------ acting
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

    # ------------------------------------------------------------------ logger, callbacks, learn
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
        check_callback("callback", callback)
        if isinstance(callback, list):
            callback = CallbackList(callback)
        if not isinstance(callback, BaseCallback):
            callback = ConvertCallback(callback)
        if progress_bar:
            callback = CallbackList([callback, ProgressBarCallback()])
        callback.init_callback(self)
        return callback

    def learn(
        self: SelfAlgo,
        total_timesteps: int,
        callback: BaseCallback | list[BaseCallback] | Callable[..., bool] | None = None,
        log_interval: int = 100,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfAlgo:
        """Collect and train for ``total_timesteps`` env steps (all envs together), in the algorithm's loop.

        Where the loop stops, and how a :meth:`save` after it resumes, is the algorithm's (see its class).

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
        total_timesteps, callback, log_interval, reset_num_timesteps = self._setup_learn(
            total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar
        )
        self._run(total_timesteps, callback, log_interval, reset_num_timesteps)
        callback.on_training_end()
        return self

    def _reset_counters(self) -> None:
        """What ``learn(..., reset_num_timesteps=True)`` restarts; subclasses add their own counters."""
        self.num_timesteps, self.n_episodes = 0, 0

    def _loop_counters(self) -> dict[str, int]:
        """The loop's own counters, written by :meth:`save` beside ``num_timesteps``, ``n_episodes`` and ``n_updates``.

        The model file holds exactly ``last_target_episode`` and ``episodes_since_train``
        (:mod:`~caid_algo.common.model_file`); each loop says what they count for it.
        """
        raise NotImplementedError(f"{type(self).__name__} does not say which counters save() writes")

    def _set_loop_counters(self, counters: dict[str, int]) -> None:
        """Restore what :meth:`_loop_counters` returned (called by :meth:`load`)."""
        raise NotImplementedError(f"{type(self).__name__} does not say which counters load() restores")

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: BaseCallback | list[BaseCallback] | Callable[..., bool] | None,
        log_interval: int,
        tb_log_name: str | None,
        reset_num_timesteps: bool,
        progress_bar: bool,
    ) -> tuple[int, BaseCallback, int, bool]:
        """Check ``learn``'s arguments, restart or continue the counters, configure the logger, start the callbacks.

        :return: the total in absolute steps, the callback, ``log_interval`` and ``reset_num_timesteps``.
        """
        total_timesteps = check_int("total_timesteps", total_timesteps, low=0)
        log_interval = check_int("log_interval", log_interval, low=0)
        if tb_log_name is not None and not isinstance(tb_log_name, str):
            raise TypeError(f"tb_log_name must be None or a str, got {tb_log_name!r}")
        reset_num_timesteps = check_bool("reset_num_timesteps", reset_num_timesteps)
        progress_bar = check_bool("progress_bar", progress_bar)
        check_callback("callback", callback)
        if self.env is None:
            raise ValueError("this model has no env: load(path, env=...) to train it")
        if reset_num_timesteps:
            self._reset_counters()
        else:
            total_timesteps += self.num_timesteps
        if not getattr(self, "_custom_logger", False):
            name = tb_log_name or type(self).__name__
            self._logger = utils.configure_logger(self.verbose, self.tensorboard_log, name, reset_num_timesteps)
        self._start_time, self._start_steps = time.time_ns(), self.num_timesteps
        callback = self._init_callback(callback, progress_bar)
        callback.on_training_start(locals(), globals())
        return total_timesteps, callback, log_interval, reset_num_timesteps

    def _record_episode_stats(self, lg: Logger) -> None:
        """``rollout/``: the mean return, length and scalar ``cmarl_episode`` metrics of the last 100 episodes."""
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

    def _record_time(self, lg: Logger) -> None:
        """``time/``: episodes, fps since ``learn`` started, elapsed seconds, total steps."""
        elapsed = max((time.time_ns() - self._start_time) / 1e9, sys.float_info.epsilon)
        lg.record("time/episodes", self.n_episodes, exclude="tensorboard")
        lg.record("time/fps", int((self.num_timesteps - self._start_steps) / elapsed))
        lg.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        lg.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")

    def _dump_logs(self) -> None:
        """Write the logger's table: ``rollout/`` (with the exploration rate), ``time/`` and what was recorded."""
        lg = self.logger
        self._record_episode_stats(lg)
        lg.record("rollout/exploration_rate", self.exploration_rate)
        self._record_time(lg)
        lg.dump(step=self.num_timesteps)

    def _record_train(self, stats: dict[str, float]) -> None:
        """``train/``: one update's statistics (averaged over the updates between two dumps) and the update count."""
        for k, v in stats.items():
            self.logger.record_mean(f"train/{k}", v)
        self.logger.record("train/n_updates", self.n_updates, exclude="tensorboard")

    # ------------------------------------------------------------------ collection (both loops)
    def _start_collection(self, reset_num_timesteps: bool) -> None:
        """On the first ``learn`` with this env: the runner, resumed at the saved episode boundary where the save
        allows it (else reset with the seed), and the agents' recurrent state and last actions."""
        if self.runner is not None:
            return
        self.runner = EpisodeRunner(self.env)
        b, n = self.env.num_envs, self.dims.n_agents
        resume, self._resume = self._resume, None
        if resume is not None and resume["at_boundary"] and resume["n_envs"] == b and not reset_num_timesteps:
            self._resume_at_boundary(resume)
        else:
            self.runner.reset(seed=self.seed)
        self._hidden = self.agent.init_hidden(b, n)
        self._last = torch.full((b, n), -1, dtype=torch.long, device=self.device)

    def _resume_at_boundary(self, resume: dict[str, Any]) -> None:
        """Continue a run saved when every env had just finished an episode, as if it had never stopped.

        The unbroken run's next step is the NEXT_STEP autoreset: its actions are drawn (and
        ignored) and the env resets without a seed, drawing from its own generators. Here the
        env's generators get their saved states back, the draws of that step are made
        (:meth:`_skip_step_draws`), the step is counted, and the env is reset without a seed.
        """
        set_env_rng_states(self.env, resume["env_rngs"])
        self._skip_step_draws(self.env.num_envs)
        self.num_timesteps += self.env.num_envs
        self.runner.reset(seed=None)

    def _skip_step_draws(self, n_envs: int) -> None:
        """Make, and drop, the random draws of one collection step on ``n_envs`` envs (for the exact resume)."""
        raise NotImplementedError(f"{type(self).__name__} does not say which draws a collection step makes")

    def _collect_actions(
        self, obs: dict[str, NDArray[Any]], hidden: torch.Tensor, last: torch.Tensor
    ) -> tuple[NDArray[np.int64], torch.Tensor]:
        """The actions the loop collects with: :meth:`_act` at the exploration rate (the on-policy loop samples)."""
        return self._act(obs, hidden, last, self.exploration_rate)

    def _step_envs(self) -> tuple[NDArray[np.int64], list[Episode], list[dict[str, Any]]]:
        """One step of every env on :meth:`_collect_actions`, the agents' state cleared where an episode starts.

        :return: the actions, the episodes that ended (their return and length kept for ``rollout/``), their infos.
        """
        runner = self.runner
        start = torch.as_tensor(runner.episode_start, device=self.device)
        self._hidden = self._hidden.masked_fill(start[:, None, None], 0.0)
        self._last = self._last.masked_fill(start[:, None], -1)
        actions, self._hidden = self._collect_actions(runner.obs, self._hidden, self._last)
        self._last = torch.as_tensor(actions, device=self.device)
        episodes, infos = runner.step(actions)
        self.num_timesteps += runner.num_envs
        for ep, info in zip(episodes, infos):
            self.ep_info_buffer.append({"r": float(ep.rewards.sum()), "l": len(ep.rewards), **info})
        return actions, episodes, infos

    def _collect_until(self, total_timesteps: int, callback: BaseCallback, log_interval: int) -> bool:
        """Collect steps (:meth:`_collect_step`) until ``total_timesteps``.

        :return: whether it took a step and no callback stopped it (the loop may then finish what is in progress).
        """
        stepped = False
        while self.num_timesteps < total_timesteps:
            stepped = True
            if not self._collect_step(callback, log_interval):
                return False
        return stepped

    def _collect_step(self, callback: BaseCallback, log_interval: int) -> bool:
        """One step of the loop's collection (and its updates); False when a callback stops training."""
        raise NotImplementedError(f"{type(self).__name__} does not say how it collects")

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
        cls: type[SelfAlgo],
        path: str,
        env: EnvLike | None = None,
        device: str | torch.device = "auto",
        *,
        n_envs: int | None = None,
        allow_other_task: bool = False,
    ) -> SelfAlgo:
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
            format than 2 (format 2 and 3 files load), of another algorithm (the message says which ``load`` to
            use) or inconsistent.
        :raises ValueError: if ``env``'s spaces differ from the saved ones, or its task does (see above).
        """
        path = check_path("path", path)
        if not path.endswith(".zip") and not os.path.isfile(path):
            path += ".zip"
        return load_model(cls, path, env, check_device("device", device), n_envs, allow_other_task)
