"""The episode replay buffer: whole episodes, sampled uniformly, padded to ``[B, T, n, ...]``."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from numpy.typing import NDArray


class Episode(NamedTuple):
    """One finished episode of length L, as numpy arrays.

    :param obs: ``[L + 1, n, obs_dim]`` float32, the final observation included.
    :param state: ``[L + 1, state_dim]`` float32.
    :param action_mask: ``[L + 1, n, A]`` int8.
    :param actions: ``[L, n]`` int64.
    :param rewards: ``[L]`` float32.
    :param terminated: ``[L]`` bool, True only on a termination (never on a truncation).
    """

    obs: NDArray[np.float32]
    state: NDArray[np.float32]
    action_mask: NDArray[np.int8]
    actions: NDArray[np.int64]
    rewards: NDArray[np.float32]
    terminated: NDArray[np.bool_]


class EpisodeBatch(NamedTuple):
    """A padded batch of B episodes, T the longest length in the batch.

    ``obs``/``state``/``action_mask`` have T + 1 steps; the rest T. ``filled`` is 1 on real
    transitions, 0 on padding; ``mask`` is ``filled`` (steps after a termination are padding).
    """

    obs: torch.Tensor  # [B, T + 1, n, obs_dim]
    state: torch.Tensor  # [B, T + 1, state_dim]
    action_mask: torch.Tensor  # [B, T + 1, n, A]
    actions: torch.Tensor  # [B, T, n] long
    rewards: torch.Tensor  # [B, T, 1]
    terminated: torch.Tensor  # [B, T, 1] float
    mask: torch.Tensor  # [B, T, 1] float


def stack_episodes(episodes: list[Episode], device: torch.device | str = "cpu") -> EpisodeBatch:
    """Pad and stack episodes into an :class:`EpisodeBatch`."""
    b = len(episodes)
    t = max(len(e.rewards) for e in episodes)
    first = episodes[0]
    n, obs_dim = first.obs.shape[1:]
    obs = np.zeros((b, t + 1, n, obs_dim), np.float32)
    state = np.zeros((b, t + 1, first.state.shape[1]), np.float32)
    avail = np.ones((b, t + 1, n, first.action_mask.shape[2]), np.int8)  # padding: all allowed, never used
    actions = np.zeros((b, t, n), np.int64)
    rewards = np.zeros((b, t, 1), np.float32)
    terminated = np.zeros((b, t, 1), np.float32)
    filled = np.zeros((b, t, 1), np.float32)
    for i, e in enumerate(episodes):
        length = len(e.rewards)
        obs[i, : length + 1], state[i, : length + 1], avail[i, : length + 1] = e.obs, e.state, e.action_mask
        actions[i, :length], rewards[i, :length, 0], terminated[i, :length, 0] = e.actions, e.rewards, e.terminated
        filled[i, :length] = 1.0
    as_t = lambda x: torch.as_tensor(x, device=device)  # noqa: E731
    return EpisodeBatch(
        as_t(obs), as_t(state), as_t(avail), as_t(actions), as_t(rewards), as_t(terminated), as_t(filled)
    )


class EpisodeReplayBuffer:
    """A ring buffer of whole episodes (PyMARL2's ``ReplayBuffer``), stored unpadded.

    Episodes are kept at their own length, so memory is the sum of what was played:
    ``4 * (n * obs_dim + state_dim) + n * (A + 8) + 5`` bytes per stored transition.

    :param capacity: episodes kept; the oldest are dropped first.
    :param seed: seed of the sampling generator.
    """

    def __init__(self, capacity: int, seed: int | None = None) -> None:
        if capacity < 1:
            raise ValueError(f"buffer capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.episodes: list[Episode] = []
        self.pos = 0
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return len(self.episodes)

    def add(self, episode: Episode) -> None:
        """Store one episode, overwriting the oldest when full."""
        if len(self.episodes) < self.capacity:
            self.episodes.append(episode)
        else:
            self.episodes[self.pos] = episode
        self.pos = (self.pos + 1) % self.capacity

    def can_sample(self, batch_size: int) -> bool:
        """:return: whether ``batch_size`` episodes are stored."""
        return len(self.episodes) >= batch_size

    def sample(self, batch_size: int, device: torch.device | str = "cpu") -> EpisodeBatch:
        """Draw ``batch_size`` distinct episodes uniformly and pad them to the longest one."""
        if not self.can_sample(batch_size):
            raise ValueError(f"buffer holds {len(self.episodes)} episodes, cannot sample {batch_size}")
        idx = self.rng.choice(len(self.episodes), size=batch_size, replace=False)
        return stack_episodes([self.episodes[i] for i in idx], device)

    def bytes_per_transition(self) -> float:
        """:return: stored bytes divided by stored transitions."""
        steps = sum(len(e.rewards) for e in self.episodes)
        total = sum(sum(a.nbytes for a in e) for e in self.episodes)
        return total / max(steps, 1)
