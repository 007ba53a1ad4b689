"""A short ``learn`` of every algorithm on a task of each environment family: physics, skirmish, traffic.

QMIX, VDN, QPLEX and CAID on physics are in test_algorithms.py (with the API around ``learn``); here every
class trains, logs finite losses (each its own), acts within the env's action masks and evaluates.
"""

import gymnasium as gym
import numpy as np
import pytest

import cmarl_envs  # noqa: F401  (registers the ids)
from caid_algo import CAID, COLA, CWQMIX, OWQMIX, QMIX, RIIT, RODE, ROMA, VMIX

SMALL = {"n_envs": 2, "batch_size": 2, "buffer_size": 8, "target_update_interval": 2}
#: each algorithm with settings that train within a few dozen steps, and the statistics of its own its train() logs
ALGORITHMS = {
    QMIX: (SMALL, ("loss",)),
    CAID: (SMALL, ("loss",)),
    CWQMIX: (SMALL, ("loss", "qmix_loss", "central_loss")),
    OWQMIX: (SMALL, ("loss", "qmix_loss", "central_loss")),
    COLA: (SMALL, ("loss", "contrastive_loss")),
    ROMA: (SMALL, ("loss", "ce_loss", "dis_loss")),
    RODE: ({**SMALL, "role_interval": 2}, ("loss", "role_loss")),
    VMIX: ({"n_envs": 2, "train_every_episodes": 2}, ("loss",)),
    RIIT: ({"n_envs": 2, "train_every_episodes": 2, "batch_size": 2, "off_batch_size": 2, "buffer_size": 8,
            "learning_starts": 2, "target_update_interval": 2}, ("critic_loss", "actor_loss")),
}  # fmt: skip
BASELINES = [c for c in ALGORITHMS if c not in (QMIX, CAID)]


def ids(cls):
    return cls.__name__


def check_trained(model, steps):
    _, stats = ALGORITHMS[type(model)]
    assert model.num_timesteps >= steps and model.n_updates >= 1
    values = model.logger.name_to_value
    for key in stats:
        assert np.isfinite(values[f"train/{key}"]), key


def check_acts_within_masks(model, venv):
    obs, _ = venv.reset(seed=1)
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (venv.num_envs, model.dims.n_agents)
    chosen = np.take_along_axis(obs["action_mask"], actions[..., None], axis=-1)
    assert np.all(chosen == 1)


@pytest.mark.parametrize("cls", BASELINES, ids=ids)
def test_every_baseline_learns_on_physics(cls):
    kwargs, _ = ALGORITHMS[cls]
    # RODE clusters its action space once, after its first N steps: within the run here
    extra = {"role_action_spaces_update_start": 150} if cls is RODE else {}
    model = cls("cmarl_envs/Balance-v0", seed=0, **kwargs, **extra)
    model.learn(300)
    check_trained(model, 300)
    if cls is RODE:
        assert model.clustered
        assert model.role_action_spaces.shape == (min(5, model.dims.n_actions), model.dims.n_actions)
    check_acts_within_masks(model, gym.make_vec("cmarl_envs/Balance-v0", num_envs=2))
    result = model.evaluate(2, env=gym.make_vec("cmarl_envs/Balance-v0", num_envs=2), seed=0)
    assert np.isfinite(result["return_mean"]) and 0.0 <= result["fell_mean"] <= 1.0


@pytest.mark.parametrize("cls", list(ALGORITHMS), ids=ids)
def test_every_algorithm_learns_on_skirmish(cls):
    kwargs, _ = ALGORITHMS[cls]
    model = cls(gym.make_vec("cmarl_envs/Protoss5Vs5-v0", num_envs=2, max_cycles=30), seed=0, **kwargs)
    model.learn(200)
    check_trained(model, 200)
    infos = list(model.ep_info_buffer)
    assert infos and all("battle_won" in i for i in infos)  # SMACv2's statistic reaches the logger's buffer
    check_acts_within_masks(model, gym.make_vec("cmarl_envs/Protoss5Vs5-v0", num_envs=2, max_cycles=30))
    result = model.evaluate(2, env=gym.make_vec("cmarl_envs/Protoss5Vs5-v0", num_envs=2, max_cycles=30), seed=0)
    assert 0.0 <= result["battle_won_mean"] <= 1.0


@pytest.mark.sumo
@pytest.mark.parametrize("cls", list(ALGORITHMS), ids=ids)
def test_every_algorithm_learns_on_traffic(cls):
    kwargs, _ = ALGORITHMS[cls]
    # one SUMO per process: two envs in two worker processes
    venv = gym.make_vec("cmarl_envs/TrafficGrid3x4-v0", num_envs=2, vectorization_mode="async", max_cycles=12)
    try:
        model = cls(venv, seed=0, **kwargs)
        model.learn(60)
        check_trained(model, 60)
        infos = list(model.ep_info_buffer)
        assert infos and all(np.isfinite(i["mean_delay"]) for i in infos)  # traffic metrics reach the logger
        check_acts_within_masks(model, venv)
    finally:
        venv.close()
