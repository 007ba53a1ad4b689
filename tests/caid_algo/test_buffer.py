"""The episode buffer's sampling, and the runner's truncation / termination handling."""

import numpy as np
import pytest
from coordination_game import PATTERNS, CoordinationGame

from caid_algo.common.buffer import Episode, EpisodeReplayBuffer
from caid_algo.common.runner import EpisodeRunner, make_vector_env


def _episode(length, tag):
    return Episode(
        obs=np.full((length + 1, 2, 3), tag, np.float32),
        state=np.zeros((length + 1, 4), np.float32),
        action_mask=np.ones((length + 1, 2, 5), np.int8),
        actions=np.zeros((length, 2), np.int64),
        rewards=np.full(length, tag, np.float32),
        terminated=np.zeros(length, bool),
    )


def test_ring_buffer_and_sampling():
    buf = EpisodeReplayBuffer(capacity=4, seed=0)
    for tag in range(6):
        buf.add(_episode(tag + 1, tag))
    assert len(buf) == 4
    assert sorted(float(e.rewards[0]) for e in buf.episodes) == [2, 3, 4, 5]  # the two oldest were dropped
    with pytest.raises(ValueError, match="cannot sample"):
        buf.sample(5)
    batch = buf.sample(4)
    assert batch.obs.shape == (4, 7, 2, 3) and batch.actions.shape == (4, 6, 2)  # padded to the longest (6 steps)
    lengths = batch.mask[:, :, 0].sum(1).tolist()
    assert sorted(lengths) == [3, 4, 5, 6]  # without replacement
    for i, length in enumerate(lengths):
        tag = int(batch.rewards[i, 0, 0])
        assert int(length) == tag + 1
        assert (batch.rewards[i, int(length) :] == 0).all()
        assert (batch.obs[i, : int(length) + 1] == tag).all()  # final observation stored
    assert buf.bytes_per_transition() > 0


def test_runner_truncation_and_termination():
    venv = make_vector_env(lambda: CoordinationGame(episode_len=3, terminate_on_success=True), n_envs=2)
    runner = EpisodeRunner(venv)
    runner.reset(seed=1)
    contexts = [int(o[0, 1]) for o in runner.obs["obs"]]  # the context one-hot's second entry
    wrong = np.array([[2, 2], [2, 2]])
    right = np.array([PATTERNS[c] for c in contexts])
    done, _ = runner.step(np.stack([right[0], wrong[1]]))  # env 0 succeeds and terminates at step 1
    assert len(done) == 1 and done[0].terminated.tolist() == [True] and done[0].obs.shape == (2, 2, 2)
    runner.step(wrong)  # env 0 resets (action ignored), env 1 plays step 2
    assert runner.episode_start.tolist() == [True, False]
    done, infos = runner.step(wrong)  # env 1 reaches the time limit: truncated, never terminated
    assert len(done) == 1 and done[0].terminated.tolist() == [False, False, False]
    assert infos[0]["length"] == 3 and infos[0]["success"] == 0.0
