"""Issue 28 (env side): ``reset(options=...)`` refuses unknown keys, a vector env's first reset
resets every env, and ``env.context`` passes back to ``reset`` as it is, derived keys included."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest
from envtools import TASK_NAMES
from stub_task import MaskedLineEnv, _MaskedLine

import cmarl_envs
from cmarl_envs.core.registry import make_vector

NON_TRAFFIC = [name for name in TASK_NAMES if cmarl_envs.core.registry.family(name) != "traffic"]
#: one task of each native-vector family (physics, skirmish)
ONE_PER_FAMILY = ["balance", "protoss_5_vs_5"]


# --------------------------------------------------------------------------- unknown option keys
@pytest.mark.parametrize("name", ONE_PER_FAMILY)
def test_parallel_env_refuses_an_unknown_option_key_and_names_the_known_ones(name):
    env = cmarl_envs.make(name)
    env.reset(seed=0)
    before = env.context
    for options, shown in (({"contxt": {}}, "'contxt'"), ({"context": {}, 7: 1}, "7"), ({"reset_mask": None}, "")):
        with pytest.raises(ValueError, match=r"options has unknown key\(s\) " + re.escape(shown)) as err:
            env.reset(seed=1, options=options)
        assert "expected keys among ['context']" in str(err.value)
    assert env.context == before, "a refused reset leaves the episode as it was"
    env.reset(seed=0, options={"context": {}})  # the known key, empty: accepted


@pytest.mark.parametrize("name", ONE_PER_FAMILY)
def test_joint_view_refuses_an_unknown_option_key(name):
    joint = gym.make(cmarl_envs.gym_id(name))
    with pytest.raises(ValueError, match=r"unknown key\(s\) 'contxt': expected keys among \['context'\]"):
        joint.reset(seed=0, options={"contxt": {"drag": 0.3}})


@pytest.mark.parametrize("name", ONE_PER_FAMILY)
def test_make_vec_refuses_an_unknown_option_key(name):
    vec = gym.make_vec(cmarl_envs.gym_id(name), num_envs=2)
    with pytest.raises(ValueError, match=r"unknown key\(s\) 'contxt': expected keys among \['context', 'reset_mask'\]"):
        vec.reset(seed=0, options={"contxt": {}})
    vec.reset(seed=0, options={"reset_mask": np.ones(2, bool), "context": {}})


def test_gymnasium_sync_vector_env_still_passes_reset_mask():
    """Gymnasium's own vector envs take ``reset_mask`` out before resetting a sub-env."""
    vec = gym.make_vec("cmarl_envs/Balance-v0", num_envs=2, vectorization_mode="sync")
    vec.reset(seed=0)
    vec.reset(options={"reset_mask": np.array([False, True]), "context": {"drag": 0.3}})
    assert vec.envs[1].unwrapped.env.context["drag"] == 0.3


# --------------------------------------------------------------------------- the first reset
@pytest.mark.parametrize("mask", [[False, False, False], [True, False, True]])
def test_the_first_reset_must_reset_every_env(mask):
    vec = make_vector("balance", num_envs=3)
    with pytest.raises(ValueError, match=r"reset_mask=.* leaves env\(s\) \[[0-9, ]+\] without a first reset"):
        vec.reset(seed=0, options={"reset_mask": np.array(mask)})
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((3, 4), np.int64))
    vec.reset(seed=0)
    vec.reset(seed=1, options={"reset_mask": np.array(mask)})  # later: any mask, all False included
    vec.step(np.zeros((3, 4), np.int64))


def test_the_sharded_vector_env_checks_the_first_reset_too():
    vec = make_vector("balance", num_envs=3, num_workers=2, start_method="fork")
    try:
        with pytest.raises(ValueError, match=r"leaves env\(s\) \[0, 1, 2\] without a first reset"):
            vec.reset(seed=0, options={"reset_mask": np.zeros(3, bool)})
        with pytest.raises(ValueError, match=r"unknown key\(s\) 'contxt'"):
            vec.reset(seed=0, options={"contxt": {}})
        vec.reset(seed=0)
        vec.reset(seed=0, options={"reset_mask": np.array([False, False, True])})
    finally:
        vec.close()


# --------------------------------------------------------------------------- context round trip
@pytest.mark.parametrize("name", NON_TRAFFIC)
def test_env_context_passes_back_to_reset_as_it_is(name):
    env = cmarl_envs.make(name)
    obs, _ = env.reset(seed=3)
    context = env.context
    again, _ = env.reset(seed=99, options={"context": context})
    assert env.context == context
    assert all(np.array_equal(obs[a], again[a]) for a in obs)


def test_a_schedule_passes_back_when_the_features_give_it():
    env = MaskedLineEnv()
    env.reset(seed=0)
    context = env.context
    assert context["schedule"][1]["start"] == context["switch"]
    env.reset(seed=5, options={"context": context})
    assert env.context == context
    vec = cmarl_envs.core.vector.BatchedJointVectorEnv(_MaskedLine, num_envs=2)
    vec.reset(seed=0, options={"context": context})
    assert all(c == context for c in vec.engine.contexts)


def test_a_schedule_that_the_features_do_not_give_is_refused():
    env = MaskedLineEnv()
    env.reset(seed=0)
    context = env.context
    before = env.context
    other = {**context, "schedule": [{"name": "morning", "start": 0}, {"name": "evening", "start": 99}]}
    with pytest.raises(ValueError, match=r"context 'schedule' = .* differs from .*'start': " + str(context["switch"])):
        env.reset(options={"context": other})
    with pytest.raises(ValueError, match=r"context 'schedule' = 5 differs"):
        env.reset(options={"context": {**context, "schedule": 5}})
    with pytest.raises(ValueError, match=r"accepted only next to all of them .* missing \['start'\]"):
        env.reset(options={"context": {"switch": 3, "schedule": context["schedule"]}})
    assert env.context == before


def test_a_schedule_on_a_task_without_one_is_refused():
    env = cmarl_envs.make("balance")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="this task has no in-episode schedule"):
        env.reset(options={"context": {**env.context, "schedule": [{"name": "morning", "start": 0}]}})


def test_pettingzoos_probe_key_is_ignored_with_a_warning():
    """PettingZoo's api tests call ``reset(seed=0, options={"options": 1})``: warned, not refused."""
    from pettingzoo.test import parallel_api_test

    env = cmarl_envs.make("balance")
    with pytest.warns(UserWarning, match=r"options\['options'\] is ignored: PettingZoo's API tests pass it"):
        env.reset(seed=0, options={"options": 1})
    with pytest.raises(ValueError, match=r"unknown key\(s\) 'contxt'"):
        env.reset(seed=0, options={"options": 1, "contxt": {}})
    with pytest.warns(UserWarning, match="is ignored"):
        parallel_api_test(cmarl_envs.make("balance", masked_actions="noop"), num_cycles=5)


@pytest.mark.sumo
def test_the_traffic_context_passes_back_schedule_included():
    """The case the issue reports (``unknown context feature 'schedule'``), fixed in the core."""
    pytest.importorskip("libsumo")
    env = cmarl_envs.make("traffic_grid3x4", max_cycles=20)
    try:
        env.reset(seed=0)
        context = env.context
        assert "schedule" in context
        env.reset(seed=1, options={"context": context})
        assert env.context == context
        with pytest.raises(ValueError, match="context 'schedule' = .* differs from"):
            env.reset(options={"context": {**context, "schedule": [{"name": "morning", "start": 0}]}})
    finally:
        env.close()
