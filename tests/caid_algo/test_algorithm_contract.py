"""The contract every algorithm the library ships keeps: save/load to identical behaviour, and resume == unbroken run.

One suite for all eleven classes, so that a new algorithm gets the same checks by adding a line to
``ALGORITHMS``. What is particular to an algorithm (Q* of Weighted QMIX, COLA's teacher, ROMA's role noise,
RODE's clustering, the actor-critics' counters) stays in its own test file.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch
from coordination_game import CoordinationGame

import cmarl_envs
from caid_algo import CAID, COLA, CWQMIX, OWQMIX, QMIX, QPLEX, RIIT, RODE, ROMA, VDN, VMIX
from caid_algo.common.on_policy import OnPolicyAlgorithm

SMALL = {"batch_size": 2, "buffer_size": 8, "target_update_interval": 3}
#: settings under which each algorithm updates within a few dozen steps of the coordination game
ALGORITHMS = {
    QMIX: SMALL,
    VDN: SMALL,
    QPLEX: SMALL,
    CAID: SMALL,
    CWQMIX: SMALL,
    OWQMIX: SMALL,
    COLA: SMALL,
    ROMA: SMALL,
    # the one clustering falls between the resume's save (step 29) and its end
    RODE: {**SMALL, "role_interval": 2, "role_action_spaces_update_start": 40},
    VMIX: {"train_every_episodes": 2},
    RIIT: {"train_every_episodes": 2, "learning_starts": 2, "batch_size": 2, "off_batch_size": 2, "buffer_size": 8,
           "target_update_interval": 3},
}  # fmt: skip
IDS = [cls.__name__ for cls in ALGORITHMS]
#: steps of an unbroken run and of the first half of a resumed one: each half ends where an episode (off-policy)
#: or an update (on-policy: one every 2 episodes of 6 steps) does, so the save falls at a boundary
RESUME = {"off": (58, 29), "on": (40, 20)}


def game():
    return CoordinationGame()


def joint_venv(n=3):
    return gym.vector.SyncVectorEnv([lambda: cmarl_envs.wrappers.JointAgentEnv(CoordinationGame())] * n)


def assert_same_networks(a, b):
    for part in ("online", "target"):
        saved, restored = getattr(a, part).state_dict(), getattr(b, part).state_dict()
        assert set(saved) == set(restored)
        for k, v in saved.items():
            torch.testing.assert_close(restored[k], v, rtol=0, atol=0, msg=f"{part}.{k}")


def has_replay(model):
    return hasattr(model, "save_replay_buffer")  # on-policy VMIX keeps no episodes


@pytest.mark.parametrize("cls", ALGORITHMS, ids=IDS)
def test_save_load_round_trip(cls, tmp_path):
    model = cls(game, n_envs=2, seed=1, **ALGORITHMS[cls])
    model.learn(60)
    assert model.n_updates >= 2
    model.save(tmp_path / "model")
    loaded = cls.load(tmp_path / "model.zip")
    assert loaded.hparams == model.hparams
    assert (loaded.num_timesteps, loaded.n_episodes, loaded.n_updates) == (
        model.num_timesteps, model.n_episodes, model.n_updates)  # fmt: skip
    assert loaded._loop_counters()["last_target_episode"] == model._loop_counters()["last_target_episode"]
    assert_same_networks(model, loaded)
    venv = joint_venv()
    first_obs, _ = venv.reset(seed=5)
    obs, s1, s2, first_actions = first_obs, None, None, None
    for t in range(7):  # the recurrent state (and RODE's held role) travels in the state across an episode end
        a1, s1 = model.predict(obs, s1, episode_start=np.full(3, t == 0), deterministic=True)
        a2, s2 = loaded.predict(obs, s2, episode_start=np.full(3, t == 0), deterministic=True)
        np.testing.assert_array_equal(a1, a2)
        for x, y in zip(s1, s2, strict=True):
            np.testing.assert_array_equal(x, y)
        first_actions = a1 if first_actions is None else first_actions
        obs, *_ = venv.step(a1)
    # episode_start resets the carried state: the first step's actions again
    np.testing.assert_array_equal(loaded.predict(first_obs, s2, episode_start=np.ones(3, bool), deterministic=True)[0],
                                  first_actions)  # fmt: skip
    # the model's generator is saved too: the same exploratory draws
    np.testing.assert_array_equal(model.predict(obs)[0], loaded.predict(obs)[0])
    with pytest.raises(ValueError, match="no env"):
        loaded.learn(10)
    other = VDN if cls is QMIX else QMIX
    with pytest.raises(ValueError, match=f"use {cls.__name__}.load"):
        other.load(tmp_path / "model.zip")
    resumed = cls.load(tmp_path / "model.zip", env=game)
    resumed.learn(20, reset_num_timesteps=False)
    assert resumed.num_timesteps >= model.num_timesteps + 20 and resumed.n_updates > model.n_updates


@pytest.mark.parametrize("cls", ALGORITHMS, ids=IDS)
def test_resume_equals_unbroken_run(cls, tmp_path):
    """learn(T) in one go == learn(T / 2), save (and the replay buffer), load, learn the rest: the same weights."""
    kwargs = {"n_envs": 1, "seed": 4, **ALGORITHMS[cls]}
    total, half = RESUME["on" if issubclass(cls, OnPolicyAlgorithm) else "off"]
    unbroken = cls(game, **kwargs)
    unbroken.learn(total)
    first = cls(game, **kwargs)
    first.learn(half)
    first.save(tmp_path / "half")
    if has_replay(first):
        first.save_replay_buffer(tmp_path / "half.npz")
    resumed = cls.load(tmp_path / "half.zip", env=game)
    if has_replay(first):
        resumed.load_replay_buffer(tmp_path / "half.npz")
    resumed.learn(total - resumed.num_timesteps, reset_num_timesteps=False)
    assert (resumed.num_timesteps, resumed.n_episodes) == (unbroken.num_timesteps, unbroken.n_episodes)
    assert resumed.n_updates == unbroken.n_updates > first.n_updates > 0
    assert resumed._loop_counters() == unbroken._loop_counters()
    assert_same_networks(unbroken, resumed)
    if has_replay(unbroken):  # the same episodes, and the buffer's generator carried over: the same next sample
        assert len(resumed.replay_buffer) == len(unbroken.replay_buffer)
        np.testing.assert_array_equal(resumed.replay_buffer.sample(2).obs, unbroken.replay_buffer.sample(2).obs)
    if cls is RODE:  # the resumed half crossed the one clustering
        assert unbroken.clustered and resumed.clustered and not first.clustered
        assert torch.equal(resumed.role_action_spaces, unbroken.role_action_spaces)
