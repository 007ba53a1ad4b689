"""TD(lambda) targets and masks on hand-made episodes, against hand-computed values."""

import numpy as np
import pytest
import torch

from caid_algo.common.buffer import Episode, stack_episodes
from caid_algo.common.targets import td_lambda_targets


def _episode(rewards, terminated):
    length = len(rewards)
    return Episode(
        obs=np.zeros((length + 1, 2, 3), np.float32),
        state=np.zeros((length + 1, 4), np.float32),
        action_mask=np.ones((length + 1, 2, 5), np.int8),
        actions=np.zeros((length, 2), np.int64),
        rewards=np.asarray(rewards, np.float32),
        terminated=np.asarray(terminated, bool),
    )


def test_td_lambda_by_hand():
    g, lam = 0.9, 0.5
    # episode A: 3 steps, truncated (bootstraps at its final observation); episode B: 2 steps, terminated
    batch = stack_episodes([_episode([1.0, 2.0, 3.0], [0, 0, 0]), _episode([1.0, 5.0], [0, 1])])
    assert batch.mask[:, :, 0].tolist() == [[1, 1, 1], [1, 1, 0]]
    assert batch.terminated[:, :, 0].tolist() == [[0, 0, 0], [0, 1, 0]]
    q = torch.tensor([[10.0, 20.0, 30.0, 40.0], [7.0, 8.0, 9.0, 99.0]]).unsqueeze(-1)  # [B, T + 1, 1]
    out = td_lambda_targets(batch.rewards, batch.terminated, batch.mask, q, g, lam)[..., 0]
    # A: G2 = 3 + .9*40 = 39; G1 = 2 + .9*(.5*30 + .5*39) = 33.05; G0 = 1 + .9*(.5*20 + .5*33.05) = 24.8725
    # B: G1 = 5 (terminated: no bootstrap); G0 = 1 + .9*(.5*8 + .5*5) = 6.85; padding 0
    expected = torch.tensor([[24.8725, 33.05, 39.0], [6.85, 5.0, 0.0]])
    torch.testing.assert_close(out, expected)


def test_lambda_zero_is_one_step():
    batch = stack_episodes([_episode([1.0, 2.0], [0, 0])])
    q = torch.tensor([[[3.0], [4.0], [5.0]]])
    out = td_lambda_targets(batch.rewards, batch.terminated, batch.mask, q, 0.5, 0.0)
    torch.testing.assert_close(out[0, :, 0], torch.tensor([1 + 0.5 * 4, 2 + 0.5 * 5]))


@pytest.mark.parametrize("lam", [0.0, 0.6, 1.0])
def test_padding_does_not_leak(lam):
    """Padded steps get target 0 and garbage Q-values after an episode never reach it."""
    batch = stack_episodes([_episode([1.0], [0]), _episode([1.0, 1.0, 1.0], [0, 0, 0])])
    q1 = torch.ones(2, 4, 1)
    q2 = q1.clone()
    q2[0, 2:] = 1e6  # beyond episode 0's final observation
    a = td_lambda_targets(batch.rewards, batch.terminated, batch.mask, q1, 0.99, lam)
    b = td_lambda_targets(batch.rewards, batch.terminated, batch.mask, q2, 0.99, lam)
    torch.testing.assert_close(a, b)
    assert a[0, 1:].abs().sum() == 0
