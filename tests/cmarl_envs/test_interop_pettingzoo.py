"""Consumers: PettingZoo's own test helpers and conversions, one env of each family.

Random-action helpers sample without masks; the masked families run them through
``masked_actions="noop"`` or the shipped :class:`~cmarl_envs.wrappers.MaskedSamplingParallelEnv`.
"""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test
from pettingzoo.utils.conversions import aec_to_parallel, parallel_to_aec

import cmarl_envs
from cmarl_envs.core.engine import episode_stats
from cmarl_envs.wrappers import MaskedSamplingParallelEnv

# one env per family; traffic episodes kept short (each step is 5 simulated seconds)
FAMILIES = {"balance": {}, "protoss_5_vs_5": {}, "traffic_grid3x4": {"max_cycles": 6}}
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")  # PettingZoo's helpers warn instead of failing


def make(name: str, **kwargs):
    return cmarl_envs.make(name, **{**FAMILIES[name], **kwargs})


@pytest.mark.parametrize("name", FAMILIES)
def test_parallel_api_test_with_masks_in_the_observation(name):
    parallel_api_test(make(name, action_mask_in_obs=True), num_cycles=20)


@pytest.mark.parametrize("name", FAMILIES)
def test_parallel_api_test_on_flat_observations_with_the_noop_policy(name):
    parallel_api_test(make(name, masked_actions="noop"), num_cycles=20)


@pytest.mark.parametrize("wrap", ["noop", "wrapper"])
@pytest.mark.parametrize("name", FAMILIES)
def test_parallel_seed_test(name, wrap):
    if wrap == "noop":
        parallel_seed_test(lambda: make(name, masked_actions="noop"))
    else:
        parallel_seed_test(lambda: MaskedSamplingParallelEnv(make(name)))


@pytest.mark.parametrize("name", FAMILIES)
def test_aec_api_test_after_parallel_to_aec(name):
    api_test(parallel_to_aec(make(name, action_mask_in_obs=True)), num_cycles=20)
    api_test(parallel_to_aec(make(name, masked_actions="noop")), num_cycles=20)


@pytest.mark.parametrize("name", FAMILIES)
def test_aec_round_trip_keeps_episode_statistics(name):
    env = aec_to_parallel(parallel_to_aec(make(name, max_cycles=5)))
    obs, infos = env.reset(seed=0)
    rng = np.random.default_rng(0)
    while env.agents:
        actions = {a: env.action_space(a).sample(infos[a]["action_mask"]) for a in env.agents}
        env.action_space(env.agents[0]).seed(int(rng.integers(1 << 30)))
        obs, _, _, _, infos = env.step(actions)
    assert episode_stats(infos["agent_0"])["length"] == 5


@pytest.mark.parametrize("name", ["protoss_5_vs_5", "traffic_grid3x4"])
def test_noop_policy_replaces_and_counts_masked_actions(name):
    env = make(name, masked_actions="noop")
    obs, infos = env.reset(seed=0)
    assert all(infos[a]["masked_action_replaced"] == 0 for a in env.agents)
    replaced = 0
    while env.agents:
        masks = {a: infos[a]["action_mask"] for a in env.agents}
        t = env.num_steps % 2  # traffic: alternate the greens, so that min_green masks the switch back
        actions = {a: int(np.flatnonzero(masks[a] == 0)[0]) if (masks[a] == 0).any() else t for a in env.agents}
        want = sum(int(not masks[a][actions[a]]) for a in actions)
        obs, _, _, _, infos = env.step(actions)
        assert sum(infos[a]["masked_action_replaced"] for a in infos) == want
        replaced += want
    assert replaced > 0
    assert (
        episode_stats(infos["agent_0"])["masked_actions_replaced"]
        == replaced
        == env.metrics()["masked_actions_replaced"]
    )


def test_noop_policy_acts_as_the_first_legal_action():
    """A replaced action steps the env exactly as the first legal action would."""
    a, b = make("protoss_5_vs_5", masked_actions="noop"), make("protoss_5_vs_5")
    _, ia = a.reset(seed=1)
    _, ib = b.reset(seed=1)
    for _ in range(10):
        masks = {n: ia[n]["action_mask"] for n in a.agents}
        bad = {n: int(np.flatnonzero(m == 0)[0]) if (m == 0).any() else 1 for n, m in masks.items()}
        first = {n: bad[n] if masks[n][bad[n]] else int(np.flatnonzero(masks[n])[0]) for n in bad}
        oa, _, _, _, ia = a.step(bad)
        ob, _, _, _, ib = b.step(first)
        assert all(np.array_equal(oa[n], ob[n]) for n in oa)
        if not a.agents:
            break


def test_masked_action_raises_by_default_and_names_the_policy():
    env = make("protoss_5_vs_5")
    _, infos = env.reset(seed=0)
    name = next(a for a in env.agents if (infos[a]["action_mask"] == 0).any())
    bad = int(np.flatnonzero(infos[name]["action_mask"] == 0)[0])
    actions = {a: int(np.flatnonzero(infos[a]["action_mask"])[0]) for a in env.agents} | {name: bad}
    with pytest.raises(ValueError, match='is masked out.*masked_actions="noop"'):
        env.step(actions)
    with pytest.raises(ValueError, match="masked_actions='skip'"):
        make("protoss_5_vs_5", masked_actions="skip")
    make("balance", masked_actions="noop")  # accepted (nothing is ever masked) on physics


@pytest.mark.parametrize("name", FAMILIES)
def test_infos_are_numbers_and_arrays_with_the_same_keys_at_every_step(name):
    for kwargs in ({}, {"action_mask_in_obs": True}):
        env = MaskedSamplingParallelEnv(make(name, max_cycles=5, **kwargs))
        obs, infos = env.reset(seed=0)
        keys = set(infos["agent_0"])
        assert ("action_mask" in keys) != bool(kwargs), "the mask sits in the observation or the infos, not both"
        assert "episode" not in keys and "context_id" not in keys
        while env.agents:
            obs, _, _, _, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
            for info in infos.values():
                assert set(info) == keys
                assert all(isinstance(v, (int, float, np.ndarray, np.number, bool, np.bool_)) for v in info.values())
