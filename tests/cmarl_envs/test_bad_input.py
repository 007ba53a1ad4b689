"""Bad input gets a clear error naming the agent, the value and what was expected."""

from __future__ import annotations

import numpy as np
import pytest
from stub_task import MaskedLineEnv

import cmarl_envs


def test_masked_action_is_rejected_not_changed():
    env = MaskedLineEnv(permute_agents=False)
    _, infos = env.reset(seed=0, options={"context": {"start": 0}})
    assert infos["agent_1"]["action_mask"].tolist() == [1, 0, 1]
    with pytest.raises(ValueError, match=r"agent_1: action 1 is masked out; allowed actions are \[0, 2\]"):
        env.step({"agent_0": 0, "agent_1": 1})
    env.step({"agent_0": 2, "agent_1": 2})
    _, _, _, _, infos = env.step({"agent_0": 1, "agent_1": 0})  # allowed now
    assert infos["agent_0"]["action_mask"].tolist() == [1, 0, 1]


def test_masked_obs_mode_carries_the_mask():
    env = MaskedLineEnv(action_mask_in_obs=True)
    obs, _ = env.reset(seed=0, options={"context": {"start": 0}})
    assert obs["agent_0"]["action_mask"].tolist() == [1, 0, 1]
    assert env.observation_space("agent_0").contains(obs["agent_0"])


@pytest.fixture
def env():
    e = cmarl_envs.make("balance", max_cycles=3)
    e.reset(seed=0)
    return e


def test_action_outside_the_space(env):
    with pytest.raises(ValueError, match=r"agent_2: action 9 is outside Discrete\(9\)"):
        env.step({a: (9 if a == "agent_2" else 0) for a in env.agents})
    with pytest.raises(ValueError, match=r"agent_0: action -1 is outside Discrete\(9\)"):
        env.step({a: -1 for a in env.agents})
    with pytest.raises(ValueError, match=r"agent_1: action 2.5 is not an integer"):
        env.step({a: (2.5 if a == "agent_1" else 0) for a in env.agents})


def test_continuous_action_outside_the_box():
    env = cmarl_envs.make("balance", continuous_actions=True)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"agent_3: action \[1.5, 0.0\] is outside Box\(-1, 1"):
        env.step({a: np.array([1.5, 0.0]) if a == "agent_3" else np.zeros(2) for a in env.agents})
    with pytest.raises(ValueError, match=r"agent_0: .*shape \(3,\), expected \(2,\)"):
        env.step({a: np.zeros(3) for a in env.agents})
    with pytest.raises(ValueError, match="outside"):
        env.step({a: np.array([np.nan, 0.0]) for a in env.agents})


def test_unknown_and_missing_agents(env):
    with pytest.raises(ValueError, match=r"unknown agent 'agent_9'"):
        env.step({**{a: 0 for a in env.agents}, "agent_9": 0})
    with pytest.raises(ValueError, match=r"no action given for live agent\(s\) \['agent_3'\]"):
        env.step({a: 0 for a in env.agents if a != "agent_3"})
    with pytest.raises(ValueError, match="unknown agent"):
        env.observation_space("adversary_0")


def test_step_after_the_end_and_before_reset(env):
    for _ in range(3):
        env.step({a: 0 for a in env.agents})
    assert env.agents == []
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step({a: 0 for a in env.possible_agents})
    fresh = cmarl_envs.make("balance")
    with pytest.raises(RuntimeError, match="reset"):
        fresh.step({a: 0 for a in fresh.possible_agents})
    with pytest.raises(RuntimeError, match="reset"):
        fresh.state()


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="n_discrete_actions=7"):
        cmarl_envs.make("balance", n_discrete_actions=7)
    with pytest.raises(ValueError, match="render_mode='humane'"):  # "human" is a mode since issue 28
        cmarl_envs.make("balance", render_mode="humane")
    with pytest.raises(ValueError, match="max_cycles=0"):
        cmarl_envs.make("balance", max_cycles=0)
    with pytest.raises(ValueError, match="continuous actions have no mask"):
        cmarl_envs.make("balance", continuous_actions=True, action_mask_in_obs=True)
    with pytest.raises(ValueError, match="unknown task 'balanse'"):
        cmarl_envs.make("balanse")
    with pytest.raises(TypeError):
        cmarl_envs.make("balance", n_agentz=3)


def test_vector_env_names_the_env_and_agent():
    import gymnasium

    vec = gymnasium.make_vec("cmarl_envs/Balance-v0", num_envs=2)
    vec.reset(seed=0)
    bad = np.zeros((2, 4), np.int64)
    bad[1, 2] = 11
    with pytest.raises(ValueError, match=r"env 1, agent_2: action 11 is outside Discrete\(9\)"):
        vec.step(bad)
