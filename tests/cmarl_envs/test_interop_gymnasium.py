"""Consumers: Gymnasium's checker and wrappers on the joint view and ``make_vec``, one env per family."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import FlattenObservation, RecordEpisodeStatistics
from gymnasium.wrappers.vector import RecordEpisodeStatistics as VectorRecordEpisodeStatistics

import cmarl_envs  # noqa: F401  (registers the ids)
from cmarl_envs.wrappers import MaskedSamplingJointEnv

FAMILIES = {
    "cmarl_envs/Balance-v0": {"max_cycles": 12},
    "cmarl_envs/Protoss5Vs5-v0": {"max_cycles": 12},
    "cmarl_envs/TrafficGrid3x4-v0": {"max_cycles": 6},
}
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")  # check_env warns on wrapped envs


@pytest.mark.parametrize("env_id", FAMILIES)
def test_check_env_with_the_noop_policy_and_with_the_masked_sampling_wrapper(env_id):
    check_env(gymnasium.make(env_id, masked_actions="noop", **FAMILIES[env_id]).unwrapped, skip_render_check=True)
    check_env(MaskedSamplingJointEnv(gymnasium.make(env_id, **FAMILIES[env_id]).unwrapped), skip_render_check=True)


@pytest.mark.parametrize("env_id", FAMILIES)
def test_record_episode_statistics_beside_ours(env_id):
    env = RecordEpisodeStatistics(gymnasium.make(env_id, masked_actions="noop", **FAMILIES[env_id]))
    env.action_space.seed(0)
    env.reset(seed=0)
    done, total = False, 0.0
    while not done:
        _, reward, term, trunc, info = env.step(env.action_space.sample())
        total, done = total + reward, term or trunc
    assert info["episode"]["r"] == pytest.approx(total) == pytest.approx(info["cmarl_episode"]["return"])
    assert info["episode"]["l"] == info["cmarl_episode"]["length"]
    env.close()


@pytest.mark.parametrize("env_id", FAMILIES)
def test_vector_record_episode_statistics_beside_ours(env_id):
    vec = VectorRecordEpisodeStatistics(
        gymnasium.make_vec(env_id, num_envs=2, masked_actions="noop", **FAMILIES[env_id])
    )
    vec.action_space.seed(0)
    vec.reset(seed=0)
    totals = np.zeros(2)
    for _ in range(FAMILIES[env_id]["max_cycles"]):
        _, reward, term, trunc, info = vec.step(vec.action_space.sample())
        totals += reward
        if (term | trunc).all():
            break
    ended = info["_episode"]
    assert ended.any() and (ended == info["_cmarl_episode"]).all()
    np.testing.assert_allclose(info["episode"]["r"][ended], info["cmarl_episode"]["return"][ended], rtol=1e-5)
    np.testing.assert_allclose(info["episode"]["r"][ended], totals[ended], rtol=1e-5)
    assert (info["episode"]["l"][ended] == info["cmarl_episode"]["length"][ended]).all()
    assert (info["masked_action_replaced"] >= 0).all() and info["masked_action_replaced"].shape[0] == 2
    vec.close()


@pytest.mark.parametrize("env_id", FAMILIES)
def test_flatten_observation(env_id):
    env = FlattenObservation(gymnasium.make(env_id, masked_actions="noop", **FAMILIES[env_id]))
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs) and obs.ndim == 1
    for _ in range(3):
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
    env.close()
