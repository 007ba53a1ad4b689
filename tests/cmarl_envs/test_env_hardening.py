"""Issue 12 (env side): every public argument is checked, nothing is coerced, and a refused call changes nothing.

The property tests (hypothesis, derandomized) feed the public API of the physics and skirmish
families (constructors, ``reset``, ``step``, the joint Gymnasium view, the native vector env)
malformed arguments, seeds, options, context values and actions. Each case must end in either

* a ``ValueError`` or ``TypeError`` raised by cmarl_envs itself (the innermost frame of the
  traceback is in the package, never in numpy, numba or pymunk), with the state of the env
  unchanged (observations, context, step counter, generator); or
* acceptance, where the value is of the documented kind and arrives unchanged (``n_agents=2.9``
  is never 2 agents, ``"7.5"`` never 7.5).

``CASES`` counts the generated cases per test; ``test_zz_case_count`` prints them (``pytest -s``).
The traffic family's cases are in ``test_hardening_traffic.py``.
"""

from __future__ import annotations

import copy
import re
import traceback
from collections import Counter
from pathlib import Path
from typing import Any
from unittest import mock

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import cmarl_envs
from cmarl_envs.core.checks import is_integer, is_real
from cmarl_envs.wrappers import JointAgentEnv

PACKAGE = str(Path(cmarl_envs.__file__).parent)
CASES: Counter[str] = Counter()
OUTCOMES: Counter[str] = Counter()
PROPERTY = settings(
    max_examples=80,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)

#: values of every kind a careless caller passes
JUNK = st.one_of(
    st.integers(-3, 12),
    st.sampled_from([2**31, 2**63, -(2**63), 2**64]),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.floats(0.5, 9.5).map(lambda x: round(x, 1)),
    st.booleans(),
    st.none(),
    st.text("0123456789.-abnoy", max_size=4),
    st.complex_numbers(max_magnitude=5),
    st.integers(0, 9).map(np.int64),
    st.integers(0, 9).map(np.uint8),
    st.floats(0, 9).map(np.float32),
    st.booleans().map(np.bool_),
    st.floats(0, 9).map(np.array),  # 0-d arrays
    st.lists(st.integers(0, 3), max_size=5),
    st.lists(st.lists(st.floats(0, 2), min_size=2, max_size=2), min_size=2, max_size=4),
    st.dictionaries(st.sampled_from(["context", "x", "reset_mask"]), st.integers(0, 3), max_size=2),
    st.dictionaries(st.sampled_from(["context", "contxt", "Context", 0, None]), st.just({}), max_size=2),
    st.lists(st.booleans(), min_size=2, max_size=2).map(lambda v: {"reset_mask": np.array(v)}),
)

#: JUNK as one branch of a ``one_of`` (a bare ``one_of`` would be flattened into its 16 branches)
SOME_JUNK = st.just(None).flatmap(lambda _: JUNK)


def refused(call: Any, test: str) -> BaseException | None:
    """Run ``call``; return the exception it raised (after checking that cmarl_envs raised it), or None."""
    try:
        call()
        OUTCOMES[f"{test}: accepted"] += 1
    except (ValueError, TypeError) as e:
        OUTCOMES[f"{test}: {type(e).__name__}"] += 1
        frames = traceback.extract_tb(e.__traceback__)
        assert frames[-1].filename.startswith(PACKAGE), f"{type(e).__name__} from outside cmarl_envs: {frames[-1]}: {e}"
        assert str(e), "an error says what is wrong"
        return e
    return None


def snapshot(env: Any) -> tuple:
    """What a refused call must leave as it was: observations, context, steps, generator state."""
    eng = env.engine
    return (
        eng.observations().copy(),
        copy.deepcopy(eng.contexts),
        eng.steps.copy(),
        [r.bit_generator.state for r in eng.rngs],
        list(getattr(env, "agents", [])),
    )


def same(a: tuple, b: tuple) -> bool:
    return all((np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y) for x, y in zip(a, b))


# --------------------------------------------------------------------------- constructors
#: (task, argument, kind): kind says what may be accepted and how it must arrive
ARGUMENTS = [
    ("balance", "n_agents", "int"),
    ("balance", "max_cycles", "int"),
    ("balance", "permute_agents", "bool"),
    ("balance", "hide_context", "bool"),
    ("balance", "continuous_actions", "bool"),
    ("balance", "action_mask_in_obs", "bool"),
    ("balance", "n_discrete_actions", "int"),
    ("balance", "context_distribution", "choice"),
    ("balance", "context_selector", "choice"),
    ("balance", "contexts", "mapping"),
    ("balance", "obs_context_features", "names"),
    ("balance", "render_mode", "choice"),
    ("dispersion", "n_agents", "int"),
    ("dispersion", "n_food", "int"),
    ("dispersion", "food_radius", "real"),
    ("passage", "n_passages", "int"),
    ("wheel", "n_agents", "int"),
    ("reverse_transport", "n_agents", "int"),
    ("protoss_5_vs_5", "n_allies", "int"),
    ("protoss_5_vs_5", "n_enemies", "int"),
    ("protoss_5_vs_5", "race", "choice"),
    ("protoss_5_vs_5", "difficulty", "choice"),
    ("protoss_5_vs_5", "max_cycles", "int"),
    ("zerg_5_vs_6", "step_seconds", "real"),
    ("zerg_5_vs_6", "smacv2_observation_quirk", "bool"),
]
#: numbers of things, which are allocated as arrays
SIZES = ("n_agents", "n_food", "n_allies", "n_enemies")
#: the memory check sees a machine with 4 GB free, whatever this one has (issue 28)
MACHINE_OF_4_GB = mock.patch("cmarl_envs.core.memory.available_bytes", lambda: 4 * 10**9)
#: where an accepted value must show up unchanged
STORED = {"n_agents": "n_agents", "n_allies": "n_agents", "max_cycles": "max_cycles"}


@PROPERTY
@given(which=st.sampled_from(ARGUMENTS), value=JUNK)
def test_constructor_arguments_are_checked_never_coerced(which, value):
    name, arg, kind = which
    CASES["constructor"] += 1
    built = []
    with MACHINE_OF_4_GB:  # issue 28: sizes are checked against the memory (2**31 agents: refused)
        error = refused(lambda: built.append(cmarl_envs.make(name, **{arg: value})), "constructor")
    if error is not None:
        return
    env = built[0]
    if kind == "int":
        assert value is None or is_integer(value), f"{arg}={value!r} accepted"
        assert arg not in SIZES or value is None or value < 2**20, f"{arg}={value!r} accepted on 4 GB"
        if arg in STORED and value is not None:
            assert getattr(env, STORED[arg]) == value
            assert type(getattr(env, STORED[arg])) is int
    elif kind == "bool":
        assert isinstance(value, (bool, np.bool_)), f"{arg}={value!r} accepted"
    elif kind == "real":
        assert is_real(value) and np.isfinite(value), f"{arg}={value!r} accepted"
    elif kind == "choice":
        assert isinstance(value, str), f"{arg}={value!r} accepted"
    elif kind == "mapping":
        assert value is None or isinstance(value, dict), f"{arg}={value!r} accepted"
    elif kind == "names":
        assert value is None or isinstance(value, list), f"{arg}={value!r} accepted"
    env.reset(seed=0)
    env.close()


@PROPERTY
@given(
    name=st.sampled_from(["balance", "dispersion", "protoss_5_vs_5"]),
    num_envs=st.one_of(st.integers(1, 3), st.sampled_from([10**6, 10**7, 2**31, 2**63])),
    size=st.one_of(st.none(), st.integers(2, 6), st.sampled_from([10**4, 10**5, 2**31, 2**63])),
)
def test_sizes_are_checked_against_the_memory(name, num_envs, size):
    """Issue 28: a size the machine cannot hold is our ValueError with the figure, never SIGSEGV
    in pymunk or numpy's bare MemoryError; what fits is built."""
    CASES["sizes"] += 1
    arg = "n_allies" if name.startswith("protoss") else "n_agents"
    kwargs = {} if size is None else {arg: size}
    built = []
    with MACHINE_OF_4_GB:
        error = refused(
            lambda: built.append(cmarl_envs.core.registry.make_vector(name, num_envs=num_envs, **kwargs)), "sizes"
        )
    if error is not None:
        assert "needs about" in str(error) and "4.0 GB available" in str(error), str(error)
        return
    assert num_envs <= 3 and (size is None or size <= 6), f"num_envs={num_envs}, {arg}={size} built on 4 GB"
    built[0].close()


def test_the_issue_cases_of_constructors():
    for kwargs, message in (
        ({"n_agents": 2.5}, "n_agents must be an integer, got 2.5"),
        ({"n_agents": "4"}, "n_agents must be an integer, got '4'"),
        ({"n_agents": True}, "n_agents must be an integer, got True"),
        ({"max_cycles": 2.7}, "max_cycles must be an integer, got 2.7"),
        ({"max_cycles": "3"}, "max_cycles must be an integer, got '3'"),
        ({"permute_agents": "no"}, "permute_agents must be True or False, got 'no'"),
        ({"permute_agents": 0}, "permute_agents must be True or False, got 0"),
        ({"contexts": [{"package_mass": 3.0}]}, "contexts must be None or a dict"),
        ({"contexts": {"a": 5}}, "a context must be a dict of feature values, got 5"),
        ({"obs_context_features": "package_mass"}, "obs_context_features must be None or a list"),
        ({"context_selector": ["round_robin"]}, "context_selector="),
    ):
        with pytest.raises((TypeError, ValueError), match=re.escape(message)):
            cmarl_envs.make("balance", **kwargs)
    with pytest.raises(TypeError, match=r"n_passages must be an integer, got 1.5"):
        cmarl_envs.make("passage", n_passages=1.5)
    with pytest.raises(TypeError, match=r"n_allies must be an integer, got 2.9"):
        cmarl_envs.make("protoss_5_vs_5", n_allies=2.9)
    with pytest.raises(TypeError, match=r"num_envs must be an integer >= 1, got 2.5"):
        gym.make_vec("cmarl_envs/Balance-v0", num_envs=2.5)
    assert cmarl_envs.make("balance", n_agents=np.int64(3)).n_agents == 3
    assert cmarl_envs.make("protoss_5_vs_5", n_allies=np.int32(3)).n_agents == 3


# --------------------------------------------------------------------------- reset
@PROPERTY
@given(name=st.sampled_from(["balance", "passage", "terran_5_vs_5"]), seed=JUNK, options=JUNK)
def test_reset_seeds_and_options_are_checked(name, seed, options):
    CASES["reset"] += 1
    env = cmarl_envs.make(name)
    env.reset(seed=1)
    before = snapshot(env)
    error = refused(lambda: env.reset(seed=seed, options=options), "reset")
    if error is not None:
        assert same(before, snapshot(env)), "a refused reset changed the env"
        return
    assert seed is None or is_integer(seed), f"seed={seed!r} accepted"
    assert options is None or isinstance(options, dict), f"options={options!r} accepted"
    assert options is None or set(options) <= {"context"}, f"options={options!r} accepted (issue 28)"
    if seed is not None:
        first = env.context
        env.reset(seed=int(seed), options=options)
        assert env.context == first, "the same seed gives the same episode"


@PROPERTY
@given(name=st.sampled_from(["balance", "protoss_5_vs_5"]), seed=JUNK, options=JUNK)
def test_vector_env_first_reset_options_are_checked(name, seed, options):
    """Issue 28: unknown option keys, and a first reset that would leave an env never reset, are refused."""
    CASES["vector reset"] += 1
    vec = cmarl_envs.core.registry.make_vector(name, num_envs=2)
    if refused(lambda: vec.reset(seed=seed, options=options), "vector reset") is not None:
        with pytest.raises(RuntimeError, match="reset"):
            vec.step(np.ones((2, vec.engine.n_agents), np.int64))
        return
    assert options is None or set(options) <= {"context", "reset_mask"}, f"options={options!r} accepted"
    mask = (options or {}).get("reset_mask")
    assert mask is None or (isinstance(mask, np.ndarray) and mask.dtype == bool and mask.all()), f"{mask!r} accepted"
    assert not vec.engine.done.any(), "every env is in an episode after the first reset"


def test_the_issue_cases_of_reset():
    env = cmarl_envs.make("balance")
    env.reset(seed=1)
    for seed in (1.9, "1", True, -1):
        with pytest.raises((TypeError, ValueError), match="seed"):
            env.reset(seed=seed)
    for options in ([1], {"context": 5}, {"context": [("package_mass", 3.0)]}):
        with pytest.raises(TypeError, match="dict"):
            env.reset(options=options)
    env.reset(seed=np.int64(4))
    assert env.context == (env.reset(seed=4) and env.context)
    vec = gym.make_vec("cmarl_envs/Balance-v0", num_envs=2)
    vec.reset(seed=np.int64(0))
    for seed in (1.5, "0", True, [0, 1.5]):
        with pytest.raises((TypeError, ValueError), match="seed"):
            vec.reset(seed=seed)
    with pytest.raises(TypeError, match="options"):
        vec.reset(options=[1])
    joint = gym.make("cmarl_envs/Balance-v0")
    joint.reset(seed=np.int64(0))
    with pytest.raises(TypeError, match="seed"):
        joint.reset(seed=1.9)


# --------------------------------------------------------------------------- contexts
def context_value_strategy(feature: Any) -> st.SearchStrategy:
    inside = st.floats(feature.low, feature.high)
    if feature.integer:
        inside = st.integers(int(feature.low), int(feature.high))
    n = feature.size
    good = inside if n is None else st.lists(inside, min_size=n, max_size=n)
    as_arrays = good.map(np.array)
    as_strings = good.map(lambda v: str(v) if n is None else [str(x) for x in v])
    nested = st.lists(st.lists(inside, min_size=1, max_size=2), min_size=1, max_size=n or 2)
    return st.one_of(good, as_arrays, as_strings, nested, SOME_JUNK)


@PROPERTY
@given(data=st.data(), name=st.sampled_from(["balance", "wheel", "dispersion", "protoss_5_vs_5"]))
def test_context_values_are_checked_never_coerced(data, name):
    CASES["context"] += 1
    env = cmarl_envs.make(name)
    env.reset(seed=0)
    feature = data.draw(st.sampled_from(env.get_context_features()))
    value = data.draw(context_value_strategy(feature))
    before = snapshot(env)
    pinned = refused(lambda: env.reset(options={"context": {feature.name: value}}), "context")
    if pinned is not None:
        assert same(before, snapshot(env)), "a refused context changed the env"
    explicit = refused(lambda: cmarl_envs.make(name, contexts={"c": {feature.name: value}}), "contexts=")
    assert (pinned is None) == (explicit is None), "pinned and explicit contexts are checked alike"
    if pinned is not None:
        return
    got = env.context[feature.name]
    if feature.size is None:
        scalar = value[()] if isinstance(value, np.ndarray) else value
        assert is_real(scalar) and got == scalar, f"{value!r} arrived as {got!r}"
    else:
        assert len(value) == feature.size and np.ndim(value) == 1, f"{value!r} accepted"
        assert all(is_real(v) for v in value) and got == [float(v) for v in value], f"{value!r} arrived as {got!r}"


@PROPERTY
@given(returned=JUNK)
def test_what_a_context_selector_returns_is_checked(returned):
    """Issue 28: a callable selector's return value is an id of ``contexts``, or our error."""
    CASES["selector"] += 1
    contexts = {"a": {"package_mass": 2.0}, 3: {"package_mass": 9.0}}
    env = cmarl_envs.make("balance", contexts=contexts, context_selector=lambda *_: returned)
    if refused(lambda: env.reset(seed=0), "selector") is not None:
        return
    assert is_integer(returned) and returned == 3, f"{returned!r} accepted"
    assert env.context["package_mass"] == 9.0


def test_the_issue_cases_of_contexts():
    env = cmarl_envs.make("balance")
    for value in ("7.5", True, np.bool_(True), 3 + 0j):
        with pytest.raises(ValueError, match="package_mass' must be a number"):
            env.reset(options={"context": {"package_mass": value}})
    env.reset(options={"context": {"package_mass": np.array(5.0)}})
    assert env.context["package_mass"] == 5.0 and type(env.context["package_mass"]) is float
    with pytest.raises(ValueError, match="flat list of 4"):
        env.reset(options={"context": {"agent_force_scale": [[1.0, 1.0], [1.0, 1.0]]}})
    with pytest.raises(ValueError, match="must be a number"):
        env.reset(options={"context": {"agent_force_scale": ["1", "1", "1", "1"]}})
    with pytest.raises(ValueError, match="permutation"):
        env.reset(options={"context": {"agent_to_entity": [True, False, 2, 3]}})


# --------------------------------------------------------------------------- step
def action_strategy(n_actions: int) -> st.SearchStrategy:
    return st.one_of(st.integers(-2, n_actions + 2), st.integers(0, n_actions - 1).map(np.int64), SOME_JUNK)


@PROPERTY
@given(data=st.data(), name=st.sampled_from(["balance", "dispersion", "protoss_5_vs_5", "zerg_5_vs_6"]))
def test_step_actions_are_checked(data, name):
    CASES["step"] += 1
    env = cmarl_envs.make(name)
    _, infos = env.reset(seed=0)
    actions = {a: int(np.flatnonzero(infos[a]["action_mask"])[0]) for a in env.agents}
    bad_agent = data.draw(st.sampled_from(env.agents))
    actions[bad_agent] = data.draw(action_strategy(env.n_actions))
    before = snapshot(env)
    error = refused(lambda: env.step(actions), "step")
    if error is not None:
        assert same(before, snapshot(env)), "a refused step changed the env"
        assert bad_agent in str(error)
        return
    a = actions[bad_agent]
    a = a[()] if isinstance(a, np.ndarray) else a
    assert is_integer(a) and infos[bad_agent]["action_mask"][a], f"action {actions[bad_agent]!r} accepted"
    assert env.num_steps == 1


@PROPERTY
@given(
    agent=st.integers(0, 3),
    action=st.one_of(SOME_JUNK, st.lists(st.floats(-1.5, 1.5), min_size=2, max_size=2).map(np.array)),
)
def test_continuous_actions_are_checked(agent, action):
    CASES["continuous step"] += 1
    env = cmarl_envs.make("balance", continuous_actions=True)
    env.reset(seed=0)
    actions = {a: np.zeros(2, np.float32) for a in env.agents}
    actions[f"agent_{agent}"] = action
    before = snapshot(env)
    if refused(lambda: env.step(actions), "continuous step") is not None:
        assert same(before, snapshot(env))
        return
    arr = np.asarray(action)
    assert arr.shape == (2,) and arr.dtype.kind in "iuf" and (np.abs(arr) <= 1).all(), f"{action!r} accepted"


def joint_action_strategy(n: int, n_actions: int) -> st.SearchStrategy:
    ints = st.integers(-1, n_actions)
    return st.one_of(
        st.lists(ints, min_size=0, max_size=2 * n),
        st.lists(ints, min_size=n, max_size=n).map(np.array),
        st.lists(ints, min_size=n, max_size=n).map(lambda v: np.array(v)[:, None]),
        st.lists(st.integers(0, n_actions), min_size=n, max_size=n).map(lambda v: np.array(v, np.uint64)),
        st.lists(st.floats(0, n_actions - 1), min_size=n, max_size=n),
        st.lists(st.sampled_from([0, 2**63, "1", None]), min_size=n, max_size=n),
        SOME_JUNK,
    )


@PROPERTY
@given(data=st.data(), name=st.sampled_from(["balance", "terran_5_vs_5"]))
def test_joint_view_actions_are_checked(data, name):
    CASES["joint view"] += 1
    env = gym.make(f"cmarl_envs/{''.join(p.capitalize() for p in name.split('_'))}-v0").unwrapped
    assert isinstance(env, JointAgentEnv)
    obs, _ = env.reset(seed=0)
    action = data.draw(joint_action_strategy(env.n_agents, env.n_actions))
    before = snapshot(env.env)
    if refused(lambda: env.step(action), "joint view") is not None:
        assert same(before, snapshot(env.env)), "a refused joint action changed the env"
        return
    arr = np.asarray(action)
    assert arr.shape == (env.n_agents,) and arr.dtype.kind in "iu", f"{action!r} accepted"
    assert all(obs["action_mask"][i, a] for i, a in enumerate(arr))


@PROPERTY
@given(data=st.data(), name=st.sampled_from(["balance", "protoss_5_vs_5"]), continuous=st.booleans())
def test_vector_env_actions_are_checked(data, name, continuous):
    CASES["vector env"] += 1
    if continuous and name != "balance":
        return
    vec = cmarl_envs.core.registry.make_vector(name, num_envs=2, continuous_actions=continuous)
    obs, _ = vec.reset(seed=0)
    n, A = vec.engine.n_agents, vec.engine.n_actions
    if continuous:
        action = data.draw(
            st.one_of(
                st.lists(st.floats(-2, 2), min_size=4 * n, max_size=4 * n).map(lambda v: np.reshape(v, (2, n, 2))),
                st.just(np.full((2, n, 2), "0.5")),
                st.just(np.full((2, n, 2), 0.5 + 1j)),
                SOME_JUNK,
            )
        )
    else:
        action = data.draw(
            st.one_of(
                st.lists(joint_action_strategy(n, A).filter(lambda v: np.shape(v) == (n,)), min_size=2, max_size=2),
                st.integers(0, A).map(lambda a: np.full((2, n), a, np.uint64)),
                st.just(np.full((2, n), 2**63, np.uint64)),
                SOME_JUNK,
            )
        )
    before = snapshot(vec)
    if refused(lambda: vec.step(action), "vector env") is not None:
        assert same(before, snapshot(vec)), "a refused vector action changed the env"
        return
    arr = np.asarray(action)
    if continuous:
        assert arr.shape == (2, n, 2) and arr.dtype.kind in "iuf" and (np.abs(arr) <= 1).all(), f"{action!r}"
    else:
        assert arr.shape == (2, n) and arr.dtype.kind in "iu", f"{action!r} accepted"
        assert all(obs["action_mask"][b, i, arr[b, i]] for b in range(2) for i in range(n))


def test_the_issue_cases_of_actions():
    joint = gym.make("cmarl_envs/Balance-v0").unwrapped
    joint.reset(seed=0)
    for action, message in (
        ([0] * 7, r"shape \(7,\), expected \(4,\)"),
        ([0] * 3, r"shape \(3,\), expected \(4,\)"),
        (np.zeros((4, 1), np.int64), r"shape \(4, 1\), expected \(4,\)"),
        (None, r"shape \(\), expected \(4,\)"),
        ([0.0] * 4, "must be integers"),
        (np.full(4, 2**63, np.uint64), r"agent_0: action 9223372036854775808 is outside Discrete\(9\)"),
    ):
        with pytest.raises(ValueError, match=message):
            joint.step(action)
    env = cmarl_envs.make("balance")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"agent_0: action 9223372036854775808 is outside Discrete\(9\)"):
        env.step({a: 2**63 if a == "agent_0" else 0 for a in env.agents})
    cont = cmarl_envs.make("balance", continuous_actions=True)
    cont.reset(seed=0)
    for bad in (["0.5", "0.5"], np.array([0.5 + 1j, 0.0]), [True, False]):
        with pytest.raises(ValueError, match="agent_0: .*real numbers"):
            cont.step({a: bad if a == "agent_0" else [0.0, 0.0] for a in cont.agents})
    vec = gym.make_vec("cmarl_envs/Balance-v0", num_envs=2)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"env 0, agent_0: action 9223372036854775808 is outside"):
        vec.step(np.full((2, 4), 2**63, np.uint64))


# --------------------------------------------------------------------------- close
@pytest.mark.parametrize("name", ["balance", "passage", "protoss_5_vs_5"])
def test_step_and_reset_after_close_raise(name):
    env = cmarl_envs.make(name)
    _, infos = env.reset(seed=0)
    env.close()
    env.close()  # twice is fine
    with pytest.raises(RuntimeError, match="closed"):
        env.step({a: int(np.flatnonzero(infos[a]["action_mask"])[0]) for a in env.agents})
    with pytest.raises(RuntimeError, match="closed"):
        env.reset(seed=0)
    joint = gym.make(f"cmarl_envs/{''.join(p.capitalize() for p in name.split('_'))}-v0")
    obs, _ = joint.reset(seed=0)
    joint.close()
    with pytest.raises(RuntimeError, match="closed"):
        joint.step(np.argmax(obs["action_mask"], axis=1))
    vec = cmarl_envs.core.registry.make_vector(name, num_envs=2)
    obs, _ = vec.reset(seed=0)
    vec.close()
    with pytest.raises(RuntimeError, match="closed"):
        vec.step(np.argmax(obs["action_mask"], axis=2))
    with pytest.raises(RuntimeError, match="closed"):
        vec.reset(seed=0)


def test_zz_case_count():
    """Prints how many cases the property tests generated (run with ``-s`` to see it)."""
    total = sum(CASES.values())
    print(f"\nhypothesis cases generated: {total} {dict(sorted(CASES.items()))}")
    print(f"outcomes: {dict(sorted(OUTCOMES.items()))}")
    if len(CASES) == 10:  # the whole file ran
        assert total >= 400
