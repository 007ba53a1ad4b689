"""The environment contract of DESIGN.md, checked on every task that imports."""

from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest
from envtools import TASK_NAMES, MaskedJointSampling, MaskedSampling, has_mask, legal, legal_joint, rejects_continuous
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

import cmarl_envs
from cmarl_envs.core.engine import episode_stats
from cmarl_envs.core.registry import NATIVE_VECTOR_FAMILIES, family, gym_id, task_module
from cmarl_envs.core.vector import BatchedJointVectorEnv

MODES = {
    "discrete": {},
    "masked_obs": {"action_mask_in_obs": True},
    "continuous": {"continuous_actions": True},
}


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", TASK_NAMES)
def test_pettingzoo_parallel_api(name, mode):
    if mode == "continuous" and rejects_continuous(name):
        pytest.skip(f"{name} has discrete actions only")
    if mode == "discrete" and has_mask(name):
        pytest.skip("parallel_api_test honours masks only inside a dict observation (the masked_obs mode)")
    parallel_api_test(cmarl_envs.make(name, max_cycles=60, **MODES[mode]), num_cycles=150)


@pytest.mark.parametrize("continuous", [False, True])
@pytest.mark.parametrize("name", TASK_NAMES)
def test_pettingzoo_seed(name, continuous):
    if continuous and rejects_continuous(name):
        pytest.skip(f"{name} has discrete actions only")
    wrap = MaskedSampling if has_mask(name) else (lambda env: env)  # its sampler ignores masks
    kwargs = {"continuous_actions": True} if continuous else {}
    parallel_seed_test(lambda: wrap(cmarl_envs.make(name, max_cycles=60, **kwargs)), num_cycles=150)


@pytest.mark.parametrize("name", TASK_NAMES)
def test_aec_conversion(name):
    api_test(task_module(name).env(max_cycles=30), num_cycles=60)


@pytest.mark.parametrize("continuous", [False, True])
@pytest.mark.parametrize("name", TASK_NAMES)
def test_gymnasium_check_env_on_joint_view(name, continuous):
    if continuous and rejects_continuous(name):
        pytest.skip(f"{name} has discrete actions only")
    env = gymnasium.make(gym_id(name), max_cycles=30, **({"continuous_actions": True} if continuous else {}))
    check_env(MaskedJointSampling(env.unwrapped) if has_mask(name) else env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert "context" in info and "context_id" in info


@pytest.mark.parametrize("name", TASK_NAMES)
def test_infos_spaces_rewards_and_endings(name):
    env = cmarl_envs.make(name, max_cycles=25)
    obs, infos = env.reset(seed=3)
    space = env.observation_space(env.possible_agents[0])
    assert all(env.observation_space(a) is space for a in env.possible_agents)
    assert all(env.action_space(a) is env.action_space(a) for a in env.possible_agents)
    rng = np.random.default_rng(0)
    for _ in range(env.max_cycles):
        for a in env.possible_agents:
            mask = infos[a]["action_mask"]
            assert mask.dtype == np.int8 and mask.shape == (env.n_actions,)
            assert obs[a].dtype == np.float32 and space.contains(obs[a])
        assert env.state_space.contains(env.state())
        obs, rew, term, trunc, infos = env.step(
            {a: legal(infos[a]["action_mask"], int(rng.integers(env.n_actions))) for a in env.agents}
        )
        assert len(set(rew.values())) == 1, "the team reward is the same for every agent"
        if any(term.values()) or any(trunc.values()):
            break
    assert not env.agents
    assert all(term.values()) or all(trunc.values())
    assert not (any(term.values()) and any(trunc.values())), "a termination is never also a truncation"
    if all(trunc.values()):
        assert env.num_steps == env.max_cycles
    episode = episode_stats(infos[env.possible_agents[0]])
    assert episode["length"] == env.num_steps
    assert episode["return"] == pytest.approx(env.metrics()["return"])
    json.dumps(env.context)


@pytest.mark.parametrize("name", TASK_NAMES)
def test_full_episode_is_a_function_of_seed_and_actions(name):
    if family(name) == "traffic":
        pytest.skip(
            "draws actions from range(5) but traffic has Discrete(2) (the next green phase); "
            "tests/cmarl_envs/traffic checks the same property with its own actions"
        )
    actions = np.random.default_rng(1).integers(0, 5, size=(40, 16))

    def run():
        env = cmarl_envs.make(name, max_cycles=40)
        obs, infos = env.reset(seed=11)
        trace = [np.stack(list(obs.values()))]
        for a in actions:
            if not env.agents:
                break
            obs, rew, _, _, infos = env.step(
                {n: legal(infos[n]["action_mask"], int(a[i])) for i, n in enumerate(env.agents)}
            )
            trace.append(np.stack(list(obs.values())))
        return np.stack(trace), env.context

    (o1, c1), (o2, c2) = run(), run()
    np.testing.assert_array_equal(o1, o2)
    assert c1 == c2


@pytest.mark.parametrize("name", TASK_NAMES)
def test_rgb_array_frame(name):
    env = cmarl_envs.make(name, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0, "the frame shows something"
    assert cmarl_envs.make(name).render() is None


@pytest.mark.parametrize("name", TASK_NAMES)
def test_native_vector_env_matches_single_envs(name):
    if family(name) not in NATIVE_VECTOR_FAMILIES:
        pytest.skip(f"{name}: no native vector env (one simulation per process)")
    B, steps, seed = 3, 12, 5
    vec = gymnasium.make_vec(gym_id(name), num_envs=B, max_cycles=5)
    assert isinstance(vec, BatchedJointVectorEnv)
    singles = [gymnasium.make(gym_id(name), max_cycles=5) for _ in range(B)]
    vobs, _ = vec.reset(seed=seed)
    sobs = [e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]
    actions = np.random.default_rng(0).integers(
        0, vec.single_action_space.nvec[0], size=(steps, *vec.action_space.shape)
    )
    done = np.zeros(B, bool)
    for a in actions:
        a = legal_joint(vobs["action_mask"], a)
        for i in range(B):
            for key in ("obs", "state", "action_mask"):
                np.testing.assert_array_equal(vobs[key][i], sobs[i][key])
        vobs, vrew, vterm, vtrunc, _ = vec.step(a)
        for i, e in enumerate(singles):
            if done[i]:  # NEXT_STEP autoreset: the step after an end resets
                sobs[i], _ = e.reset()
                assert vrew[i] == 0.0
                continue
            sobs[i], r, te, tr, _ = e.step(a[i])
            assert vrew[i] == pytest.approx(r) and vterm[i] == te and vtrunc[i] == tr
        done = vterm | vtrunc


def test_vector_infos_hold_copies_of_the_ended_contexts():
    # callers keep infos across steps: the context an ended episode reports must not alias the
    # engine's live one, nor share its per-entity lists (copy_tree's fast path for lists of atoms)
    env = gymnasium.make_vec(gym_id("dispersion"), num_envs=3, max_cycles=4)
    env.reset(seed=0)
    eng = env.unwrapped.engine
    live = [json.loads(json.dumps(c)) for c in eng.contexts]
    for _ in range(4):
        _, _, term, trunc, info = env.step(np.zeros((3, env.single_action_space.shape[0]), np.int64))
    assert (term | trunc).all()
    for b in range(3):
        reported = info["context"][b]
        assert reported == live[b] and reported is not eng.contexts[b]
        lists = [k for k, v in reported.items() if isinstance(v, list)]
        assert "agent_to_entity" in lists
        for k in lists:
            assert reported[k] is not eng.contexts[b][k]
            reported[k].append(-1)  # a caller editing its info leaves the engine's context alone
        assert eng.contexts[b] == live[b]
