"""Learning checks on the tiny contextual coordination game: QMIX and CAID clearly beat a random policy."""

import pytest
from coordination_game import CoordinationGame

from caid_algo import CAID, QMIX, QPLEX, VDN

RANDOM_RETURN = 5 / 9  # 5 steps, success probability 1/9 each
OPTIMAL_RETURN = 5.0
FAST = {
    "n_envs": 4,
    "batch_size": 32,
    "buffer_size": 500,
    "exploration_steps": 1000,
    "target_update_interval": 20,
    "learning_rate": 3e-3,
}


@pytest.mark.parametrize("cls", [QMIX, CAID])
def test_beats_random_on_contextual_coordination(cls):
    model = cls(lambda: CoordinationGame(), seed=0, **FAST)
    model.learn(3000)
    result = model.evaluate(20, seed=100)
    assert result["return_mean"] >= 0.8 * OPTIMAL_RETURN > 4 * RANDOM_RETURN
    assert result["success_mean"] >= 0.8


@pytest.mark.expensive
@pytest.mark.parametrize("cls", [QMIX, VDN, QPLEX, CAID])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_beats_random_over_seeds(cls, seed):
    model = cls(lambda: CoordinationGame(), seed=seed, **FAST)
    model.learn(6000)
    assert model.evaluate(40, seed=200)["return_mean"] >= 0.7 * OPTIMAL_RETURN > 6 * RANDOM_RETURN
