"""``OnPolicyAlgorithm``: the on-policy loop of the actor-critics VMIX and RIIT (SB3's ``OnPolicyAlgorithm``).

On :class:`~caid_algo.common.base.BaseMARLAlgorithm` it adds a stochastic decentralised policy
(masked softmax per agent, :mod:`~caid_algo.common.categorical`), the collection of a batch of
whole episodes with :class:`~caid_algo.common.runner.EpisodeRunner`, one call of :meth:`train`
on that batch, after which the loop drops it, and the exact resume at an episode boundary.
A subclass builds its networks (:meth:`_setup_model`), gives the policy (:meth:`_policy`)
and trains (:meth:`train`); an algorithm that reuses recent episodes (RIIT) keeps them itself.
"""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from stable_baselines3.common.callbacks import BaseCallback

from caid_algo.common.base import BaseMARLAlgorithm, RecurrentState
from caid_algo.common.buffer import Episode
from caid_algo.common.categorical import explore, sample
from caid_algo.common.checks import check_bool
from caid_algo.common.runner import EnvLike, JointDims

__all__ = ["OnPolicyAlgorithm"]


class OnPolicyAlgorithm(BaseMARLAlgorithm):
    """Collect ``train_every_episodes`` whole episodes with the current policy, train on them, drop them.

    Acting is decentralised: each agent samples from its masked softmax policy over its own
    inputs (mixed with a uniform choice over its allowed actions at :attr:`exploration_rate`);
    :meth:`evaluate` and ``predict(deterministic=True)`` take each agent's most probable allowed action,
    as PyMARL2 tests (``test_greedy``). The draws come from the model's generator, saved with it.

    :meth:`learn` collects whole batches, as SB3's on-policy loop collects whole rollouts: it
    stops at the first update at or after ``total_timesteps``, so ``num_timesteps`` may exceed the
    total by less than one batch of episodes. When the batch's last episodes end on the same step
    in every env (one env; several envs with episodes of one length), ``learn`` thus ends at an
    episode boundary with nothing pending, and a :meth:`save` there resumes exactly. When the envs'
    episodes are not aligned, an episode in progress at an update began under the previous policy
    (PyMARL2's parallel runner waits for every env instead).

    :param env: see :class:`~caid_algo.common.base.BaseMARLAlgorithm`.
    :param hparams: the subclass's checked arguments (:func:`~caid_algo.common.hparams.check_hparams` and its own).
    :param device: see :class:`~caid_algo.common.base.BaseMARLAlgorithm`.
    :param _dims: network sizes when ``env`` is None (used by :meth:`load`).
    """

    def __init__(
        self,
        env: EnvLike | None,
        hparams: dict[str, Any],
        device: str | torch.device = "auto",
        _dims: JointDims | None = None,
    ) -> None:
        super().__init__(env, hparams, device, _dims)
        # the n_envs asked for, not the env's count (a single env instance runs 1); load() keeps the saved cadence
        self.train_every_episodes = self.train_every_episodes or self.hparams["n_envs"]
        self._last_target_episode = 0
        self._rollout: list[Episode] = []  # finished episodes waiting for the next update
        self._predict_samples = False  # predict(deterministic=False) samples; evaluate() and the rest are greedy
        self._in_rollout = False
        self._setup_model()

    # ------------------------------------------------------------------ policy
    @abstractmethod
    def _policy(
        self, obs: torch.Tensor, action_mask: torch.Tensor, hidden: torch.Tensor, last: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The agents' masked policies from their own inputs (decentralised).

        :param obs: ``[B, n, o]``. :param action_mask: ``[B, n, A]``. :param hidden: ``[B, n, H]``.
        :param last: the last actions ``[B, n]`` (-1 at an episode's start).
        :return: probabilities ``[B, n, A]`` (0 on masked actions) and the new hidden state ``[B, n, H]``.
        """

    @property
    def exploration_rate(self) -> float:
        """The weight of the uniform choice mixed into the policy while collecting (0: the policy itself)."""
        return 0.0

    @torch.no_grad()
    def _act(
        self, obs: dict[str, NDArray[Any]], hidden: torch.Tensor, last: torch.Tensor, epsilon: float
    ) -> tuple[NDArray[np.int64], torch.Tensor]:
        """Greedy joint actions, or sampled ones (at ``epsilon``) inside ``predict(deterministic=False)``."""
        return self._policy_actions(obs, hidden, last, self._predict_samples, epsilon)

    @torch.no_grad()
    def _policy_actions(
        self, obs: dict[str, NDArray[Any]], hidden: torch.Tensor, last: torch.Tensor, stochastic: bool, epsilon: float
    ) -> tuple[NDArray[np.int64], torch.Tensor]:
        """Each agent's action from its policy: drawn (mixed with uniform at ``epsilon``) or the most probable.

        :return: actions ``[B, n]`` and the new hidden state ``[B, n, H]``.
        """
        o = torch.as_tensor(obs["obs"], dtype=torch.float32, device=self.device)
        avail = np.asarray(obs["action_mask"])
        probs, hidden = self._policy(o, torch.as_tensor(avail, device=self.device), hidden, last)
        p = probs.double().cpu().numpy()  # [B, n, A]
        if not stochastic:
            return p.argmax(-1).astype(np.int64), hidden
        return sample(explore(p, avail, epsilon), self._uniforms(*p.shape[:2])), hidden

    def _uniforms(self, b: int, n: int) -> NDArray[np.float64]:
        """The draws of one collection step, one per agent (the exact resume replays them)."""
        return self.rng.random((b, n))

    def predict(
        self,
        observation: dict[str, NDArray[Any]],
        state: RecurrentState | None = None,
        episode_start: NDArray[np.bool_] | None = None,
        deterministic: bool = False,
    ) -> tuple[NDArray[np.int64], RecurrentState]:
        """Joint actions from the agents' own observations (see :meth:`BaseMARLAlgorithm.predict`).

        :param deterministic: each agent's most probable allowed action (PyMARL2's test mode); otherwise a
            draw from its policy, mixed with uniform at the current exploration rate.
        """
        self._predict_samples = not check_bool("deterministic", deterministic)
        try:
            return super().predict(observation, state, episode_start, deterministic)
        finally:
            self._predict_samples = False

    # ------------------------------------------------------------------ learner
    @abstractmethod
    def train(self, episodes: list[Episode]) -> dict[str, float]:
        """Update on a batch of whole episodes that the current policy has just played.

        :return: the statistics to log (under ``train/``).
        :raises FloatingPointError: on a non-finite loss (the parameters are left untouched).
        """

    def _target_update_due(self) -> bool:
        """Whether ``target_update_interval`` episodes have passed since the last copy (and note the copy)."""
        interval = getattr(self, "target_update_interval", None)
        if interval is None or self.n_episodes - self._last_target_episode < interval:
            return False
        self._last_target_episode = self.n_episodes
        return True

    # ------------------------------------------------------------------ learn
    def _run(self, total_timesteps: int, callback: BaseCallback, log_interval: int, reset_num_timesteps: bool) -> None:
        """Collect and train until an update at or after ``total_timesteps`` (see the class docstring)."""
        self._start_collection(reset_num_timesteps)
        # whole batches: the batch in progress at the total is played to its update (as SB3 ends a rollout)
        if self._collect_until(total_timesteps, callback, log_interval):
            while self._in_rollout:
                if not self._collect_step(callback, log_interval):
                    break
        if self._in_rollout:
            self._in_rollout = False
            callback.on_rollout_end()

    def _skip_step_draws(self, n_envs: int) -> None:
        self._uniforms(n_envs, self.dims.n_agents)

    def _collect_actions(
        self, obs: dict[str, NDArray[Any]], hidden: torch.Tensor, last: torch.Tensor
    ) -> tuple[NDArray[np.int64], torch.Tensor]:
        """Actions drawn from the policies, mixed with uniform at the exploration rate."""
        return self._policy_actions(obs, hidden, last, True, self.exploration_rate)

    def _collect_step(self, callback: BaseCallback, log_interval: int) -> bool:
        if not self._in_rollout:
            self._in_rollout = True
            callback.on_rollout_start()
        actions, episodes, infos = self._step_envs()
        self._rollout.extend(episodes)
        callback.update_locals(locals())
        if not callback.on_step():
            return False
        for _ in episodes:
            self.n_episodes += 1
            if log_interval and self.n_episodes % log_interval == 0:
                self._dump_logs()
        if len(self._rollout) >= self.train_every_episodes:
            # every episode finished by now: train_every_episodes, or a few more when several end on this step
            batch, self._rollout = self._rollout, []
            self._in_rollout = False
            callback.on_rollout_end()
            self._record_train(self.train(batch))
        return True

    def _reset_counters(self) -> None:
        super()._reset_counters()
        self._last_target_episode = 0

    def _loop_counters(self) -> dict[str, int]:
        """The episode count at the last target copy, and the finished episodes waiting for the next update."""
        return {"last_target_episode": self._last_target_episode, "episodes_since_train": len(self._rollout)}

    def _set_loop_counters(self, counters: dict[str, int]) -> None:
        """The waiting episodes are not in the model file: a loaded model starts its next batch afresh."""
        self._last_target_episode = counters["last_target_episode"]
