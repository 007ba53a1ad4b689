"""A short ``learn`` of CAID and QMIX on a task of each environment family beyond physics."""

import gymnasium as gym
import numpy as np
import pytest

import cmarl_envs  # noqa: F401  (registers the ids)
from caid_algo import CAID, QMIX

SMALL = {"n_envs": 2, "batch_size": 2, "buffer_size": 8, "target_update_interval": 2}


@pytest.mark.parametrize("cls", [QMIX, CAID])
def test_short_learn_on_skirmish(cls):
    venv = gym.make_vec("cmarl_envs/Protoss5Vs5-v0", num_envs=2, max_cycles=30)
    model = cls(venv, seed=0, **SMALL)
    model.learn(200)
    assert model.n_updates >= 1
    assert np.isfinite(model.logger.name_to_value["train/loss"])
    infos = list(model.ep_info_buffer)
    assert infos and all("battle_won" in i for i in infos)  # SMACv2's statistic reaches the logger's buffer
    result = model.evaluate(2, env=gym.make_vec("cmarl_envs/Protoss5Vs5-v0", num_envs=2, max_cycles=30), seed=0)
    assert 0.0 <= result["battle_won_mean"] <= 1.0


@pytest.mark.sumo
@pytest.mark.parametrize("cls", [QMIX, CAID])
def test_short_learn_on_traffic(cls):
    # One SUMO per process: two envs in two worker processes.
    venv = gym.make_vec("cmarl_envs/TrafficGrid3x4-v0", num_envs=2, vectorization_mode="async", max_cycles=12)
    try:
        model = cls(venv, seed=0, **SMALL)
        model.learn(48)
        assert model.n_updates >= 1
        assert np.isfinite(model.logger.name_to_value["train/loss"])
        infos = list(model.ep_info_buffer)
        assert infos and all(np.isfinite(i["mean_delay"]) for i in infos)  # traffic metrics reach the logger
    finally:
        venv.close()
