"""The SB3-shaped API: learn on a physics task, predict, save/load, callbacks, helpful errors.

The save/load and replay-buffer round trips and the resume from an episode boundary are in
test_algorithm_contract.py, for every algorithm; here the resume from a learn that stopped inside an episode."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from coordination_game import CoordinationGame
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback

import cmarl_envs
from caid_algo import CAID, QMIX, QPLEX, VDN

MODELS = [QMIX, VDN, QPLEX, CAID]
SMALL = {"n_envs": 2, "batch_size": 2, "buffer_size": 8, "target_update_interval": 2}


@pytest.mark.parametrize("cls", MODELS)
def test_short_learn_on_balance(cls):
    model = cls("cmarl_envs/Balance-v0", seed=0, **SMALL)
    model.learn(400, log_interval=2)
    assert model.num_timesteps == 400
    assert model.n_updates >= 1 and model.n_episodes >= 2
    values = model.logger.name_to_value
    assert np.isfinite(values["train/loss"]) or "rollout/ep_rew_mean" in values
    obs, _ = gym.make("cmarl_envs/Balance-v0").reset(seed=3)
    actions, state = model.predict(obs, deterministic=True)
    assert actions.shape == (4,) and state[0].shape == (1, 4, 64)
    result = model.evaluate(2)
    assert np.isfinite(result["return_mean"]) and "fell_mean" in result
    assert model.runner is not None  # evaluated on a fresh copy: the training episodes go on
    on_parallel = model.evaluate(1, env=cmarl_envs.make("balance"), seed=0)
    assert np.isfinite(on_parallel["return_mean"])


class StopAfter(BaseCallback):
    def __init__(self, n):
        super().__init__()
        self.n, self.started = n, False

    def _on_training_start(self):
        self.started = True

    def _on_step(self):
        return self.n_calls < self.n


def test_callbacks(tmp_path):
    stop = StopAfter(7)
    ckpt = CheckpointCallback(save_freq=5, save_path=str(tmp_path), name_prefix="m", save_replay_buffer=True)
    model = VDN(lambda: CoordinationGame(), seed=0, **SMALL)
    model.learn(1000, callback=CallbackList([ckpt, stop]))
    assert stop.started and stop.n_calls == 7 and model.num_timesteps == 14  # stopped by returning False
    assert (tmp_path / "m_10_steps.zip").exists() and (tmp_path / "m_replay_buffer_10_steps.pkl").exists()
    VDN.load(tmp_path / "m_10_steps.zip")
    model.learn(10, progress_bar=False, callback=lambda _locals, _globals: True)


def test_same_seed_same_training():
    runs = []
    for _ in range(2):
        model = CAID(lambda: CoordinationGame(), seed=3, **SMALL)
        model.learn(60)
        runs.append([p.detach().clone() for p in model.online.parameters()])
    for a, b in zip(*runs):
        torch.testing.assert_close(a, b)


def test_helpful_errors():
    with pytest.raises(ValueError, match="discrete actions"):
        QMIX(cmarl_envs.make("balance", continuous_actions=True), n_envs=1)
    with pytest.raises(ValueError, match="n_envs=1"):
        QMIX(CoordinationGame(), n_envs=4)
    with pytest.raises(ValueError, match="Dict\\(obs, state, action_mask\\)"):
        QMIX(gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1")]))
    with pytest.raises(ValueError, match="mixer must be one of \\['qmix', 'qplex', 'vdn'\\], got 'qtran'"):
        CAID(lambda: CoordinationGame(), mixer="qtran")
    with pytest.raises(ValueError, match="td_lambda must be in"):
        QMIX(lambda: CoordinationGame(), td_lambda=1.5)
    with pytest.raises(ValueError, match="exceeds buffer_size"):
        QMIX(lambda: CoordinationGame(), batch_size=64, buffer_size=32)
    with pytest.raises(ValueError, match="identities"):
        CAID(lambda: CoordinationGame(), identities="learned")
    model = QMIX(lambda: CoordinationGame(nan_reward=True), seed=0, **SMALL)
    with pytest.raises(FloatingPointError, match="non-finite TD loss"):
        model.learn(100)


@pytest.mark.parametrize("identities", ["greedy", "index", "random", "none"])
@pytest.mark.parametrize("contextual_state", [True, False])
def test_caid_variants_train(identities, contextual_state):
    model = CAID(lambda: CoordinationGame(), identities=identities, contextual_state=contextual_state, seed=0, **SMALL)
    model.learn(30)
    assert model.n_updates >= 1
    assert ("decoder" in model.online) == (identities == "greedy")
    assert ("regulator" in model.online) == (identities != "none")


@pytest.mark.parametrize("mixer", ["vdn", "qplex"])
def test_caid_on_other_mixers(mixer):
    model = CAID(lambda: CoordinationGame(), mixer=mixer, seed=0, **SMALL)
    model.learn(30)
    assert model.n_updates >= 1


@pytest.mark.filterwarnings("ignore:rich is experimental")
def test_logger_records_env_metrics_and_progress_bar(tmp_path):
    from stable_baselines3.common.logger import configure

    model = QMIX(lambda: CoordinationGame(), seed=0, **SMALL)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(120, log_interval=10, progress_bar=True)
    header, *rows = (tmp_path / "progress.csv").read_text().strip().splitlines()
    keys = header.split(",")
    for key in ("rollout/ep_rew_mean", "rollout/success_mean", "rollout/exploration_rate", "train/loss", "time/fps"):
        assert key in keys
    assert len(rows) >= 1


def test_mismatched_env_is_refused(tmp_path):
    model = QMIX(lambda: CoordinationGame(), seed=0, **SMALL)
    model.save(tmp_path / "m.zip")
    with pytest.raises(ValueError, match="do not match"):
        QMIX.load(tmp_path / "m.zip", env="cmarl_envs/Balance-v0")
    with pytest.raises(ValueError, match="do not match"):
        model.evaluate(1, env=cmarl_envs.make("balance"))


@pytest.mark.parametrize("cls", [CAID, QMIX])
def test_resume_from_inside_an_episode_equals_unbroken_run(cls, tmp_path):
    """learn(52) in one go == learn(26), save, load, learn(the rest) with one env and the same seed.

    The game's episodes are 5 steps plus the NEXT_STEP reset step, so the k-th episode ends
    at step 6k - 1. 26 and 52 fall inside an episode, which ``learn`` plays to its end with one
    env (to 29 and 53): the save then falls at a boundary. test_algorithm_contract.py resumes every
    algorithm from a boundary.
    """
    first_steps, total = 26, 52
    kwargs = {"n_envs": 1, "batch_size": 2, "buffer_size": 8, "target_update_interval": 3, "seed": 4}
    unbroken = cls(lambda: CoordinationGame(), **kwargs)
    unbroken.learn(total)
    end = -(-(total + 1) // 6) * 6 - 1  # the first episode end at or after total
    assert unbroken.num_timesteps == end
    first = cls(lambda: CoordinationGame(), **kwargs)
    first.learn(first_steps)
    assert first.num_timesteps == 29  # the fifth episode's end
    first.save(tmp_path / "half")
    first.save_replay_buffer(tmp_path / "half.pkl")
    resumed = cls.load(tmp_path / "half.zip", env=lambda: CoordinationGame())
    resumed.load_replay_buffer(tmp_path / "half.pkl")
    resumed.learn(total - resumed.num_timesteps, reset_num_timesteps=False)
    assert resumed.num_timesteps == unbroken.num_timesteps
    assert resumed.n_updates == unbroken.n_updates > first.n_updates > 0
    for k, v in unbroken.online.state_dict().items():
        torch.testing.assert_close(resumed.online.state_dict()[k], v, rtol=0, atol=0)
    for k, v in unbroken.target.state_dict().items():
        torch.testing.assert_close(resumed.target.state_dict()[k], v, rtol=0, atol=0)
    assert len(resumed.replay_buffer) == len(unbroken.replay_buffer)
    np.testing.assert_array_equal(resumed.replay_buffer.sample(2).obs, unbroken.replay_buffer.sample(2).obs)


def test_one_env_learn_finishes_the_episode_in_progress():
    model = QMIX(lambda: CoordinationGame(), n_envs=1, batch_size=2, buffer_size=8, seed=0)
    model.learn(3)  # mid-episode: played to the end of the first episode (5 steps)
    assert model.num_timesteps == 5 and model.runner._resetting.all() and model.n_episodes == 1
    model.learn(0, reset_num_timesteps=False)  # nothing to do
    assert model.num_timesteps == 5


def test_tensorboard_log_writes_event_files(tmp_path):
    pytest.importorskip("tensorboard")
    model = QMIX(lambda: CoordinationGame(), seed=0, tensorboard_log=str(tmp_path), **SMALL)
    model.learn(120, log_interval=4, tb_log_name="run")
    events = list(tmp_path.glob("run_*/events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(events[0].parent))
    acc.Reload()
    tags = acc.Tags()["scalars"]
    for tag in ("rollout/ep_rew_mean", "rollout/exploration_rate", "train/loss", "time/fps"):
        assert tag in tags
