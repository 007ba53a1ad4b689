"""The context API: features, train/test splits, selection, pinning, permutation."""

from __future__ import annotations

import json

import numpy as np
import pytest
from envtools import PHYSICS_TASKS, TASK_NAMES, rollout
from hypothesis import given, settings
from hypothesis import strategies as st

import cmarl_envs
from cmarl_envs.core.context import ContextFeature, ContextSampler


def _constant_actions(env, steps=25):
    # A fixed, non-trivial action sequence every task accepts (Discrete(9): diagonals, axes).
    pattern = np.array([8, 8, 2, 6, 7, 5, 1, 3])
    return np.stack([np.roll(pattern, t)[: env.n_agents] % env.n_actions for t in range(steps)])


def _default_context(env) -> dict:
    return {f.name: f.default_value() for f in env.get_context_features()}


def _changed(f: ContextFeature):
    """A value of ``f`` far from its default, inside the train range."""
    lo, hi = f.train
    v = hi if abs(hi - f.default) >= abs(lo - f.default) else lo
    return v if f.size is None else [v] * f.size


@pytest.mark.parametrize("name", TASK_NAMES)
def test_every_feature_changes_dynamics_or_reward(name):
    env = cmarl_envs.make(name, permute_agents=False, max_cycles=60)
    base = _default_context(env)
    actions = _constant_actions(env)
    ref_obs, ref_rew = rollout(env, actions, options={"context": base})
    for f in env.get_context_features():
        ctx = {**base, f.name: _changed(f)}
        obs, rew = rollout(env, actions, options={"context": ctx})
        n = min(len(obs), len(ref_obs))
        differs = not np.allclose(obs[:n], ref_obs[:n]) or not np.allclose(rew[: n - 1], ref_rew[: n - 1])
        differs = differs or len(obs) != len(ref_obs)
        assert differs, f"{name}: changing {f.name} to {ctx[f.name]} changed neither observations nor rewards"


@pytest.mark.parametrize("name", TASK_NAMES)
def test_pinned_full_context_reproduces_exactly_under_any_seed(name):
    env = cmarl_envs.make(name, max_cycles=40)
    env.reset(seed=123)
    pinned = {k: v for k, v in env.context.items() if k != "schedule"}
    actions = _constant_actions(env, 30)
    o1, r1 = rollout(env, actions, seed=1, options={"context": pinned})
    assert env.context == {**pinned, **({"schedule": env.context["schedule"]} if "schedule" in env.context else {})}
    o2, r2 = rollout(env, actions, seed=2, options={"context": pinned})
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    assert env.context_id.startswith("pinned/")


@pytest.mark.parametrize("name", TASK_NAMES)
def test_same_seed_same_context_and_json(name):
    env = cmarl_envs.make(name)
    env.reset(seed=7)
    c1, id1 = env.context, env.context_id
    env.reset(seed=8)
    assert env.context != c1
    env.reset(seed=7)
    assert env.context == c1 and env.context_id == id1
    assert json.loads(json.dumps(c1)) == c1


@pytest.mark.parametrize("name", TASK_NAMES)
def test_test_split_never_overlaps_train(name):
    envs = {d: cmarl_envs.make(name, context_distribution=d) for d in ("train", "test")}
    samples = {d: [] for d in envs}
    for d, env in envs.items():
        for s in range(150):
            env.reset(seed=s)
            samples[d].append(env.context)
    for f in envs["train"].get_context_features():
        train = np.concatenate([np.ravel(c[f.name]) for c in samples["train"]])
        test = np.concatenate([np.ravel(c[f.name]) for c in samples["test"]])
        assert ((train >= f.train[0]) & (train <= f.train[1])).all(), f.name
        assert not ((test >= f.train[0]) & (test <= f.train[1])).any(), f"{f.name}: a test value fell in train"
        assert ((test >= f.low) & (test <= f.high)).all(), f.name
        assert len(np.unique(test)) > 1, f"{f.name}: the test split is not random"


@pytest.mark.parametrize("name", TASK_NAMES)
def test_bad_context_is_a_clear_error(name):
    env = cmarl_envs.make(name)
    f = env.get_context_features()[0]
    with pytest.raises(ValueError, match="unknown context feature 'no_such_feature'"):
        env.reset(seed=0, options={"context": {"no_such_feature": 1.0}})
    with pytest.raises(ValueError, match=f"{f.name}.*out of range.*{f.low}"):
        env.reset(seed=0, options={"context": {f.name: f.high + 1.0 if f.size is None else [f.high + 1.0] * f.size}})
    with pytest.raises(ValueError, match="unknown context feature"):
        cmarl_envs.make(name, contexts={"a": {"no_such_feature": 0}})
    with pytest.raises(ValueError, match="context_distribution"):
        cmarl_envs.make(name, context_distribution="validation")
    with pytest.raises(ValueError, match="obs_context_features"):
        cmarl_envs.make(name, obs_context_features=["no_such_feature"])


@pytest.mark.parametrize("name", TASK_NAMES)
def test_permutation_changes_which_body_a_name_controls(name):
    env = cmarl_envs.make(name, permute_agents=True)
    perms = set()
    for s in range(10):
        env.reset(seed=s)
        perms.add(tuple(env.context["agent_to_entity"]))
    assert len(perms) > 1
    fixed = cmarl_envs.make(name, permute_agents=False)
    fixed.reset(seed=3)
    assert fixed.context["agent_to_entity"] == list(range(fixed.n_agents))
    # The same world, two name maps: agent_0's observation follows the entity it controls.
    ctx = {k: v for k, v in fixed.context.items() if k != "schedule"}
    n = fixed.n_agents
    obs_a, _ = fixed.reset(options={"context": {**ctx, "agent_to_entity": list(range(n))}})
    rolled = list(np.roll(np.arange(n), 1))
    obs_b, _ = fixed.reset(options={"context": {**ctx, "agent_to_entity": rolled}})
    for i in range(n):
        np.testing.assert_array_equal(obs_b[f"agent_{i}"], obs_a[f"agent_{rolled[i]}"])
    with pytest.raises(ValueError, match="permutation"):
        fixed.reset(options={"context": {**ctx, "agent_to_entity": [0] * n}})


@pytest.mark.parametrize("name", PHYSICS_TASKS)
def test_acting_moves_the_body_behind_the_name(name):
    env = cmarl_envs.make(name, permute_agents=True)
    env.reset(seed=4)
    ctx = {k: v for k, v in env.context.items() if k != "schedule"}
    entity = ctx["agent_to_entity"][0]
    env.reset(options={"context": ctx})
    start = env.task.world.pos[0].copy()
    for _ in range(5):
        env.step({a: (6 if a == "agent_0" else 0) for a in env.agents})  # agent_0 pushes +x
    moved = env.task.world.pos[0] - start
    assert moved[entity, 0] > 0.005
    assert moved[entity, 0] == pytest.approx(moved[: env.n_agents, 0].max())


def test_contexts_and_selectors():
    feats = cmarl_envs.make("balance").get_context_features()
    sets = {"light": {"package_mass": 3.0}, "heavy": {"package_mass": 7.0}}
    rng = np.random.default_rng(0)
    rr = ContextSampler(feats, contexts=sets, context_selector="round_robin")
    assert [rr.next(rng)[1] for _ in range(4)] == ["light", "heavy", "light", "heavy"]
    static = ContextSampler(feats, contexts=sets, context_selector="static")
    assert {static.next(rng)[1] for _ in range(5)} == {"light"}
    rand = ContextSampler(feats, contexts=sets, context_selector="random")
    assert {rand.next(rng)[1] for _ in range(30)} == {"light", "heavy"}
    pick = ContextSampler(feats, contexts=sets, context_selector=lambda rng, ids, k: ids[-1])
    values, cid = pick.next(rng)
    assert cid == "heavy" and values["package_mass"] == 7.0
    with pytest.raises(ValueError, match="context_selector"):
        ContextSampler(feats, contexts=sets, context_selector="fifo")


def test_contexts_persist_across_resets_and_options_pin_one_episode():
    env = cmarl_envs.make("balance", contexts={0: {"package_mass": 3.5}, 1: {"package_mass": 6.5}})
    seen = []
    for s in range(4):
        env.reset(seed=s)
        seen.append((env.context_id, env.context["package_mass"]))
    assert seen == [("0", 3.5), ("1", 6.5), ("0", 3.5), ("1", 6.5)]
    env.reset(options={"context": {"package_mass": 5.0}})
    assert env.context["package_mass"] == 5.0 and env.context_id.startswith("pinned/")
    env.reset()
    assert env.context["package_mass"] in (3.5, 6.5)


def test_shown_context_features_extend_the_observation():
    hidden = cmarl_envs.make("balance")
    shown = cmarl_envs.make("balance", obs_context_features=["package_mass", "agent_force_scale"])
    everything = cmarl_envs.make("balance", hide_context=False)
    assert shown.obs_dim == hidden.obs_dim + 2
    assert everything.obs_dim == hidden.obs_dim + sum(f.obs_size for f in hidden.get_context_features())
    obs, _ = shown.reset(seed=0)
    ctx = shown.context
    for i, a in enumerate(shown.possible_agents):
        entity = ctx["agent_to_entity"][i]
        assert obs[a][-2] == pytest.approx(ctx["package_mass"])
        assert obs[a][-1] == pytest.approx(ctx["agent_force_scale"][entity]), "each agent sees its own entry"


def test_feature_declaration_is_checked():
    with pytest.raises(ValueError, match="no test range"):
        ContextFeature("x", 0.0, -1.0, 1.0, (-1.0, 1.0))
    with pytest.raises(ValueError, match="inside the bounds"):
        ContextFeature("x", 0.0, -1.0, 1.0, (-2.0, 1.0))
    f = ContextFeature("k", 3, 0, 9, (2, 7), integer=True)
    assert f.test == ((0, 1), (8, 9))
    rng = np.random.default_rng(0)
    vals = {f.sample(rng, "test") for _ in range(200)}
    assert vals == {0, 1, 8, 9}
    with pytest.raises(ValueError, match="integers"):
        f.validate(2.5)


def test_in_episode_schedule_switches_the_phase():
    from stub_task import MaskedLineEnv

    env = MaskedLineEnv()
    _, infos = env.reset(seed=0, options={"context": {"switch": 3}})
    assert env.context["schedule"] == [{"name": "morning", "start": 0}, {"name": "evening", "start": 3}]
    phases = [env.context_phase]
    for _ in range(5):
        _, _, _, _, infos = env.step({a: 0 for a in env.agents})
        phases.append(env.context_phase)
    assert phases == ["morning"] * 3 + ["evening"] * 3


@given(
    edges=st.lists(st.floats(-100, 100, allow_nan=False), min_size=4, max_size=4, unique=True).map(sorted),
    integer=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
@settings(max_examples=60, deadline=None, derandomize=True, database=None)
def test_any_declared_feature_samples_disjoint_splits(edges, integer, seed):
    low, lo, hi, high = (float(round(e)) for e in edges) if integer else edges
    if integer and len({low, lo, hi, high}) < 4:
        return
    f = ContextFeature("x", lo, low, high, (lo, hi), integer=integer, size=3)
    rng = np.random.default_rng(seed)
    for _ in range(5):
        train, test = np.array(f.sample(rng, "train")), np.array(f.sample(rng, "test"))
        assert ((train >= lo) & (train <= hi)).all()
        assert not ((test >= lo) & (test <= hi)).any()
        assert ((test >= low) & (test <= high)).all()
        assert f.validate(test.tolist()) == test.tolist()
    with pytest.raises(ValueError, match="out of range"):
        f.validate([high + 1, lo, lo])


@given(
    edges=st.lists(st.floats(-100, 100, allow_nan=False), min_size=2, max_size=2, unique=True).map(sorted),
    size=st.sampled_from([None, 1, 4]),
    seed=st.integers(0, 2**32 - 1),
)
@settings(max_examples=40, deadline=None, derandomize=True, database=None)
def test_train_draws_are_generator_uniform_draw_for_draw(edges, size, seed):
    # the sampler's fast path must keep the stream numpy's uniform gives: seeded episodes unchanged
    lo, hi = edges
    f = ContextFeature("x", lo, lo - 1, hi + 1, (lo, hi), size=size)
    ours, numpy_own = np.random.default_rng(seed), np.random.default_rng(seed)
    for _ in range(4):
        reference = [float(v) for v in numpy_own.uniform(lo, hi, size=size or 1)]
        got = f.sample(ours, "train")
        assert got == (reference[0] if size is None else reference)
        assert isinstance(got, float) if size is None else all(type(v) is float for v in got)
