"""Issue 12: model files hold data only, saves are atomic, the task is checked on load, every argument is checked.

The property tests (hypothesis, derandomized) generate malformed arguments, observations, masks,
model files and replay-buffer files. Each case must end in a clear error of a documented type
(``ValueError``, ``TypeError``, :class:`ModelFileError`, ``FileNotFoundError``) or be accepted;
a rejected call changes nothing (global generators, the buffer, the counters) and no case runs
code from a file. ``CASES`` counts the generated cases per property test (``KINDS`` per kind of
damaged file); ``test_zz_case_count`` prints them (``pytest -s``).
"""

from __future__ import annotations

import io
import json
import os
import pickle
import random
import warnings
import zipfile
from collections import Counter

import gymnasium as gym
import numpy as np
import pytest
import torch
from coordination_game import CoordinationGame
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import cmarl_envs
from caid_algo import CAID, COLA, CWQMIX, OWQMIX, QMIX, QPLEX, RODE, ROMA, VDN
from caid_algo.common import files
from caid_algo.common.files import ModelFileError

SMALL = {"n_envs": 1, "batch_size": 2, "buffer_size": 8, "target_update_interval": 2, "seed": 0}
DOCUMENTED = (ModelFileError, ValueError, TypeError, FileNotFoundError)
CASES: Counter[str] = Counter()
KINDS: Counter[str] = Counter()
PROPERTY = settings(
    max_examples=60,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


class Payload:
    """Unpickling this creates ``marker``: the code a hostile model file would run."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').close()",))


def global_rng() -> tuple:
    """Torch's, numpy's and Python's global generator states, comparable with ``==``."""
    np_state = np.random.get_state()
    return torch.get_rng_state().tolist(), np_state[1].tolist(), np_state[2:], random.getstate()


class Saved(dict):
    """The fixture's dict, with a short repr (hypothesis prints the arguments of a failing case)."""

    def __repr__(self) -> str:
        return f"Saved({self['folder']})"


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """A trained QMIX (one env, at an episode boundary), its model file and replay-buffer file."""
    folder = tmp_path_factory.mktemp("saved")
    model = QMIX(lambda: CoordinationGame(), **SMALL)
    model.learn(12)
    model.save(folder / "model.zip")
    model.save_replay_buffer(folder / "buffer.npz")
    return Saved(
        {
            "model": model,
            "folder": folder,
            "zip": (folder / "model.zip").read_bytes(),
            "buffer": (folder / "buffer.npz").read_bytes(),
            "marker": str(folder / "code_ran"),
        }
    )


def members(raw: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(raw)) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def zipped(content: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in content.items():
            zf.writestr(name, data)
    return buf.getvalue()


def payloads(marker: str) -> list[bytes]:
    """A plain pickle with a ``__reduce__`` payload, and the same inside a ``torch.save`` file."""
    torch_file = io.BytesIO()
    torch.save({"online": Payload(marker), "target": {}, "optimizer": {}}, torch_file)
    return [pickle.dumps(Payload(marker)), torch_file.getvalue()]


# ---------------------------------------------------------------------- the format
def test_model_file_is_data_only(saved):
    content = members(saved["zip"])
    assert sorted(content) == ["data.json", "parameters.pt", "rng_states.json"]
    data = json.loads(content["data.json"])
    assert data["format"] == "caid_algo.model" and data["format_version"] == 3 and data["class"] == "QMIX"
    assert data["env"]["name"] == "coordination_game_v0" and data["resume"] == {"at_boundary": True, "n_envs": 1}
    states = json.loads(content["rng_states.json"])
    assert set(states) == {"torch", "cuda", "numpy", "python", "model", "env"} and states["env"]
    torch.load(io.BytesIO(content["parameters.pt"]), weights_only=True)
    buffer = np.load(saved["folder"] / "buffer.npz", allow_pickle=False)
    meta = json.loads(str(buffer["meta"]))
    assert meta["format"] == "caid_algo.replay_buffer" and meta["n_episodes"] == len(saved["model"].replay_buffer)
    np.testing.assert_array_equal(buffer["ep0.obs"], saved["model"].replay_buffer.episodes[0].obs)


@pytest.mark.filterwarnings("ignore:Detected pickle protocol:UserWarning")  # torch, on the hostile plain pickle
def test_the_payload_is_live_and_no_load_runs_it(saved, tmp_path):
    marker = saved["marker"]
    pickle.loads(pickle.dumps(Payload(marker)))  # what the old loader did with resume.pkl
    assert os.path.exists(marker)
    os.remove(marker)
    old_format = {**members(saved["zip"]), "resume.pkl": pickle.dumps(Payload(marker))}
    del old_format["rng_states.json"]
    (tmp_path / "old.zip").write_bytes(zipped(old_format))
    with pytest.raises(ModelFileError, match=r"old\.zip: written by caid_algo before format 2.*pickled resume\.pkl"):
        QMIX.load(tmp_path / "old.zip")
    for i, payload in enumerate(payloads(marker)):
        (tmp_path / f"p{i}.zip").write_bytes(zipped({**members(saved["zip"]), "parameters.pt": payload}))
        with pytest.raises(ModelFileError, match="parameters.pt is not a weights-only torch file"):
            QMIX.load(tmp_path / f"p{i}.zip")
        (tmp_path / f"b{i}.npz").write_bytes(payload)
        with pytest.raises(ModelFileError, match="not a readable zip|no meta.npy"):
            saved["model"].load_replay_buffer(tmp_path / f"b{i}.npz")
    (tmp_path / "pickled_buffer.pkl").write_bytes(pickle.dumps({"episodes": [], "pos": 0}))
    with pytest.raises(ModelFileError, match="pickled_buffer.pkl: not a readable zip"):
        saved["model"].load_replay_buffer(tmp_path / "pickled_buffer.pkl")
    assert not os.path.exists(marker)


def test_other_algorithm_and_newer_format_are_named(saved, tmp_path):
    with pytest.raises(ModelFileError, match=r"holds a 'QMIX' model, not VDN; use QMIX\.load"):
        VDN.load(saved["folder"] / "model.zip")
    content = members(saved["zip"])
    data = json.loads(content["data.json"])
    newer = json.dumps({**data, "format_version": 4}).encode()
    (tmp_path / "new.zip").write_bytes(zipped({**content, "data.json": newer}))
    with pytest.raises(ModelFileError, match=r"format_version 4, expected one of \[2, 3\]: written by a newer"):
        QMIX.load(tmp_path / "new.zip")
    with pytest.raises(FileNotFoundError, match="no such file"):
        QMIX.load(tmp_path / "absent.zip")


# ---------------------------------------------------------------------- atomic saves
def _interrupt(monkeypatch, target, name, after=0):
    """Make ``target.name`` raise KeyboardInterrupt on its ``after + 1``-th call."""
    real, calls = getattr(target, name), []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) > after:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(target, name, interrupted)


INTERRUPTIONS = [
    (torch, "save", 0),  # while serialising the parameters (before any file exists)
    (zipfile.ZipFile, "writestr", 1),  # between two zip members
    (files.os, "fsync", 0),  # written, not yet synced
    (files.os, "replace", 0),  # synced, not yet renamed
]


@pytest.mark.parametrize(("target", "name", "after"), INTERRUPTIONS, ids=[f"{n}-{a}" for _, n, a in INTERRUPTIONS])
def test_interrupted_save_keeps_the_previous_file(target, name, after, tmp_path, monkeypatch):
    model = QMIX(lambda: CoordinationGame(), **SMALL)
    model.learn(6)
    model.save(tmp_path / "latest.zip")
    model.save_replay_buffer(tmp_path / "buffer.npz")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    model.learn(6, reset_num_timesteps=False)  # the next save would differ
    with monkeypatch.context() as m:
        _interrupt(m, target, name, after)
        with pytest.raises(KeyboardInterrupt):
            model.save(tmp_path / "latest.zip")
        if target is not torch:
            with pytest.raises(KeyboardInterrupt):
                model.save_replay_buffer(tmp_path / "buffer.npz")
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # the old files, no temporary left
    assert QMIX.load(tmp_path / "latest.zip").num_timesteps == 11
    model.load_replay_buffer(tmp_path / "buffer.npz")


# ---------------------------------------------------------------------- the task
def test_loading_onto_another_task_refuses_or_warns(tmp_path):
    model = QMIX("cmarl_envs/Balance-v0", **SMALL)
    model.save(tmp_path / "balance.zip")
    assert model.env_description["id"] == "cmarl_envs/Balance-v0"
    assert model.env_description["context"]["context_distribution"] == "train"
    with pytest.raises(ValueError, match=r"trained on another task \(env id: 'cmarl_envs/Balance-v0' -> "
                       r"'cmarl_envs/Dispersion-v0'\).*allow_other_task=True"):  # fmt: skip
        QMIX.load(tmp_path / "balance.zip", env="cmarl_envs/Dispersion-v0")
    with pytest.warns(UserWarning, match="another task"):
        QMIX.load(tmp_path / "balance.zip", env="cmarl_envs/Dispersion-v0", allow_other_task=True)
    test_env = gym.make_vec("cmarl_envs/Balance-v0", num_envs=2, context_distribution="test")
    with pytest.warns(UserWarning, match="context_distribution: 'train' -> 'test'"):
        QMIX.load(tmp_path / "balance.zip", env=test_env)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the same task as a ParallelEnv: same id, no warning
        QMIX.load(tmp_path / "balance.zip", env=cmarl_envs.make("balance"))
    with pytest.raises(TypeError, match="allow_other_task must be True or False, got 'yes'"):
        QMIX.load(tmp_path / "balance.zip", allow_other_task="yes")


def test_load_a_many_env_model_onto_one_env(tmp_path):
    model = CAID(lambda: CoordinationGame(), **{**SMALL, "n_envs": 4})
    model.learn(40)
    model.save(tmp_path / "m.zip")
    one = CAID.load(tmp_path / "m.zip", env=CoordinationGame())  # a single instance: one env, no n_envs needed
    assert one.n_envs == 1 and one.train_every_episodes == 4  # the saved cadence is kept
    one.learn(10, reset_num_timesteps=False)
    three = CAID.load(tmp_path / "m.zip", env=lambda: CoordinationGame(), n_envs=3)
    assert three.env.num_envs == 3
    with pytest.raises(ValueError, match="n_envs must be an integer >= 1, got 0"):
        CAID.load(tmp_path / "m.zip", env=lambda: CoordinationGame(), n_envs=0)


# ---------------------------------------------------------------------- arguments
BAD_ARGUMENTS = [
    ({"batch_size": 0}, ValueError, "batch_size must be an integer >= 1, got 0"),
    ({"batch_size": 2.0}, TypeError, r"batch_size must be an integer >= 1, got 2\.0 \(float\)"),
    ({"buffer_size": True}, TypeError, "buffer_size must be an integer >= 1, got True"),
    ({"exploration_initial_eps": 5}, ValueError, r"exploration_initial_eps must be in \[0, 1\], got 5"),
    ({"learning_rate": float("nan")}, ValueError, "learning_rate must be a finite number > 0, got nan"),
    ({"gamma": "0.9"}, TypeError, "gamma must be a finite number in"),
    ({"obs_agent_id": "no"}, TypeError, "obs_agent_id must be True or False, got 'no'"),
    (
        {"policy_kwargs": {"rnn_hiden_dim": 8}},
        ValueError,
        r"unknown key\(s\) \['rnn_hiden_dim'\] \('rnn_hiden_dim': did you mean 'rnn_hidden_dim'\?\); valid keys: ",
    ),
    ({"policy_kwargs": {"rnn_hidden_dim": 0}}, ValueError, r"policy_kwargs\['rnn_hidden_dim'\] must be"),
    ({"policy_kwargs": {"caid_d_model": 30}}, ValueError, "caid_d_model=30 must be a multiple of caid_n_heads=4"),
    ({"seed": -1}, ValueError, r"seed must be an integer in \[0, 4294967295\], got -1"),
    ({"seed": 1.9}, TypeError, "seed must be an integer"),
    ({"n_envs": np.float64(2)}, TypeError, "n_envs must be an integer >= 1"),
    ({"device": "gpu0"}, ValueError, "device must be 'auto', 'cpu', 'cuda'"),
    ({"verbose": 3}, ValueError, r"verbose must be an integer in \[0, 2\], got 3"),
]


@pytest.mark.parametrize(("kwargs", "error", "message"), BAD_ARGUMENTS, ids=[str(k) for k, _, _ in BAD_ARGUMENTS])
def test_bad_constructor_arguments(kwargs, error, message):
    with pytest.raises(error, match=message):
        QMIX(lambda: CoordinationGame(), **{**SMALL, **kwargs})


QMIX_SIZES = {"rnn_hidden_dim": 8, "mixing_embed_dim": 8, "hypernet_embed": 8}
CAID_SIZES = {"caid_d_model": 8, "caid_n_heads": 2, "caid_n_layers": 1}
UNREAD_SIZES = [
    (QMIX, {}, {"caid_d_model": 16}, r"\['caid_d_model'\] that QMIX does not read; it reads \['hypernet_embed', "),
    (VDN, {}, {"mixing_embed_dim": 16},
     r"\['mixing_embed_dim'\] that VDN does not read; it reads \['rnn_hidden_dim'\]$"),
    (QPLEX, {}, {"mixing_embed_dim": 16}, r"that QPLEX does not read; it reads \['hypernet_embed', 'rnn_hidden_dim'\]"),
    (CAID, {"mixer": "vdn"}, {"hypernet_embed": 16}, r"\['hypernet_embed'\] that CAID\(mixer='vdn', "),
    (CAID, {"identities": "none", "contextual_state": False}, {"caid_n_layers": 2},
     r"\['caid_n_layers'\] that CAID\(mixer='qmix', identities='none', contextual_state=False\) does not read"),
    (COLA, {}, {"caid_d_model": 16}, "that COLA does not read"),
]  # fmt: skip


@pytest.mark.parametrize(("cls", "kwargs", "sizes", "message"), UNREAD_SIZES, ids=lambda x: getattr(x, "__name__", ""))
def test_a_size_the_model_does_not_read_is_refused(cls, kwargs, sizes, message):
    # accepted and ignored, it would look like a setting that took effect
    with pytest.raises(ValueError, match=message):
        cls(lambda: CoordinationGame(), policy_kwargs=sizes, **kwargs, **SMALL)


@pytest.mark.parametrize(
    ("cls", "kwargs", "sizes"),
    [(QMIX, {}, QMIX_SIZES), (VDN, {}, {"rnn_hidden_dim": 8}), (QPLEX, {}, {"rnn_hidden_dim": 8, "hypernet_embed": 8}),
     (CAID, {}, {**QMIX_SIZES, **CAID_SIZES}), (CAID, {"mixer": "vdn"}, {"rnn_hidden_dim": 8, **CAID_SIZES}),
     (CAID, {"identities": "index", "contextual_state": False}, QMIX_SIZES), (CWQMIX, {}, QMIX_SIZES),
     (OWQMIX, {}, QMIX_SIZES), (COLA, {}, QMIX_SIZES), (ROMA, {}, QMIX_SIZES), (RODE, {}, QMIX_SIZES)],
    ids=lambda x: getattr(x, "__name__", None),
)  # fmt: skip
def test_every_size_the_model_reads_takes_effect(cls, kwargs, sizes):
    model = cls(lambda: CoordinationGame(), policy_kwargs=sizes, **kwargs, **SMALL)
    grus = [m for m in model.agent.modules() if isinstance(m, torch.nn.GRUCell)]
    assert grus and all(g.hidden_size == 8 for g in grus)
    if "mixing_embed_dim" in sizes:
        assert model.mixer.embed == 8 and model.mixer.hyper_w2[0].out_features == 8
    if "hypernet_embed" in sizes and type(model.mixer).__name__ == "QPLEXMixer":
        assert model.mixer.hyper_w[0].out_features == 8
    if "caid_d_model" in sizes:
        assert model.online["encoder"].state_proj.out_features == 8


def test_numpy_integers_are_integers():
    model = QMIX(lambda: CoordinationGame(), **{**SMALL, "batch_size": np.int64(2), "seed": np.uint32(3)})
    assert type(model.batch_size) is int and model.seed == 3
    model.learn(np.int32(5))


def test_bad_learn_evaluate_save_arguments(saved, tmp_path):
    model = saved["model"]
    steps = model.num_timesteps
    for value, error, message in [(-100, ValueError, "got -100"), (float("nan"), TypeError, "got nan"),
                                  (1e5, TypeError, r"got 100000\.0"), ("10", TypeError, "got '10'")]:  # fmt: skip
        with pytest.raises(error, match=f"total_timesteps must be an integer >= 0, {message}"):
            model.learn(value, reset_num_timesteps=False)
    with pytest.raises(TypeError, match="reset_num_timesteps must be True or False"):
        model.learn(5, reset_num_timesteps=0)
    assert model.num_timesteps == steps
    with pytest.raises(ValueError, match="n_episodes must be an integer >= 1, got 0"):
        model.evaluate(n_episodes=0)
    with pytest.raises(TypeError, match="path must be a file path .* got None"):
        model.save(None)
    with pytest.raises(TypeError, match="path must be a file path"):
        model.save_replay_buffer(None)
    with pytest.raises(ValueError, match="path must be the path of a file"):
        QMIX.load("")
    assert not os.path.exists("None.zip")


def test_bad_predict_inputs(saved):
    model = saved["model"]
    obs = np.eye(2, dtype=np.float32)  # [n=2, obs_dim=2]
    ok = np.ones((2, 3), np.int8)
    cases = [
        ({"obs": np.zeros((2, 5))}, ValueError, r"observation\['obs'\] must have shape \(2, 2\).*got \(2, 5\)"),
        ({"obs": np.zeros(4)}, ValueError, r"observation\['obs'\] must be an array of 2 or 3 dimensions"),
        ({"obs": obs, "action_mask": np.ones((2, 4))}, ValueError, r"action_mask'\] must have shape \(1, 2, 3\)"),
        ({"obs": obs, "action_mask": np.array([[1, 1, 1], [0, 0, 0]])}, ValueError, "allows no action for agent 1"),
        ({"obs": np.full((2, 2), np.nan)}, ValueError, "must hold finite values, got nan"),
        ({"obs": obs, "action_mask": ok * 2}, ValueError, "must hold 0 and 1 only"),
        ({"obs": np.array([["a", "b"], ["c", "d"]])}, TypeError, "must be a numeric array"),
        (obs, TypeError, "observation must be a dict with 'obs'"),
    ]
    for observation, error, message in cases:
        with pytest.raises(error, match=message):
            model.predict(observation)
    _, state = model.predict({"obs": obs})
    with pytest.raises(ValueError, match=r"state\[0\] \(hidden\) must have shape \(3, 2, 64\)"):
        model.predict({"obs": np.stack([obs] * 3)}, state=state)
    with pytest.raises(ValueError, match="episode_start must be 1 booleans"):
        model.predict({"obs": obs}, state=state, episode_start=np.ones(2, bool))


def test_a_failed_load_changes_no_generator(saved, tmp_path):
    content = members(saved["zip"])
    params = torch.load(io.BytesIO(content["parameters.pt"]), weights_only=True)
    params["online"]["agent.fc1.weight"] = torch.zeros(3, 3)
    buf = io.BytesIO()
    torch.save(params, buf)
    (tmp_path / "bad.zip").write_bytes(zipped({**content, "parameters.pt": buf.getvalue()}))
    torch.manual_seed(123)
    before = global_rng()
    with pytest.raises(ModelFileError, match=r"online\['agent.fc1.weight'\] is torch.float32 \(3, 3\), expected"):
        QMIX.load(tmp_path / "bad.zip", env=lambda: CoordinationGame())  # its seed reseeds while building
    assert global_rng() == before


# ---------------------------------------------------------------------- properties
WILD = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=4),
    st.lists(st.integers(0, 3), max_size=3),
    st.builds(np.int64, st.integers(-5, 10)),
    st.builds(np.float32, st.floats(-2, 2, width=32)),
    st.just({"rnn_hidden_dim": 8}),
    st.just(1j),
)
HPARAMS = ["learning_rate", "buffer_size", "batch_size", "gamma", "td_lambda", "target_update_interval",
           "max_grad_norm", "exploration_initial_eps", "exploration_final_eps", "exploration_steps",
           "train_every_episodes", "n_envs", "obs_agent_id", "policy_kwargs", "tensorboard_log", "verbose", "seed",
           "device"]  # fmt: skip


@PROPERTY
@given(name=st.sampled_from(HPARAMS), value=WILD)
def test_property_constructor_arguments(name, value):
    CASES["constructor"] += 1
    kwargs = {**SMALL, "buffer_size": 2**71, name: value}  # a huge buffer_size leaves batch_size free to vary
    if name == "n_envs" and isinstance(value, int | np.integer) and value > 4:
        return  # a valid but large number of envs would only be slow
    try:
        model = QMIX(lambda: CoordinationGame(), **kwargs)
    except (TypeError, ValueError) as e:
        assert name in str(e)
        return
    if name != "device":
        assert model.hparams[name] == value  # accepted as given, never rounded or parsed


@PROPERTY
@given(
    shape=st.lists(st.integers(0, 4), min_size=0, max_size=4),
    values=st.sampled_from([0.0, 1.0, -3.5, np.nan, np.inf]),
    mask_shape=st.one_of(st.none(), st.lists(st.integers(0, 4), min_size=0, max_size=4)),
    mask_value=st.sampled_from([0, 1, 2, -1]),
    dtype=st.sampled_from([np.float32, np.float64, np.int8, np.bool_, np.complex64, object]),
    deterministic=st.sampled_from([True, False, 1, None]),
)
def test_property_predict(saved, shape, values, mask_shape, mask_value, dtype, deterministic):
    CASES["predict"] += 1
    model = saved["model"]
    with np.errstate(invalid="ignore"):  # NaN cast to an integer dtype: whatever it becomes is a case too
        obs = np.full(shape, values).astype(dtype)
    observation = {"obs": obs}
    if mask_shape is not None:
        mask = np.ones(mask_shape, np.int8)
        mask.flat[:1] = mask_value
        observation["action_mask"] = mask
    rng = model.rng.bit_generator.state
    try:
        actions, (hidden, _) = model.predict(observation, deterministic=deterministic)
    except (TypeError, ValueError) as e:
        assert "observation" in str(e) or "deterministic" in str(e)
        assert model.rng.bit_generator.state == rng  # nothing drawn
        return
    assert actions.shape == tuple(shape[:-1]) and np.isfinite(hidden).all()
    allowed = observation.get("action_mask", np.ones((*shape[:-1], 3), np.int8))
    assert np.take_along_axis(allowed, actions[..., None], -1).all()  # always an allowed action


def _json_leaves(value, path=()):
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _json_leaves(v, (*path, k))
    elif isinstance(value, list) and value and len(value) < 10:
        for i, v in enumerate(value):
            yield from _json_leaves(v, (*path, i))
    else:
        yield path


JSON_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=6),
    st.lists(st.integers(-3, 300), max_size=4),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


def _mutated_json(raw: bytes, data, delete: bool) -> bytes:
    doc = json.loads(raw)
    leaves = list(_json_leaves(doc))
    path = data.draw(st.sampled_from(leaves))
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    if not path:
        return json.dumps(data.draw(JSON_VALUES)).encode()
    if delete and isinstance(parent, dict):
        del parent[path[-1]]
    else:
        parent[path[-1]] = data.draw(JSON_VALUES)
    return json.dumps(doc).encode()


def _drawn_file(saved, case: str, make, data):
    """Count one case of ``case`` and write the file ``make`` draws; :return: its path."""
    CASES[case] += 1
    path = saved["folder"] / case.replace(" ", "_")
    path.write_bytes(make(saved, data))
    return path


def _raw_damage(raw: bytes, kind: str, data) -> bytes:
    """Random bytes, or ``raw`` cut short."""
    if kind == "bytes":
        return data.draw(st.binary(max_size=300))
    return raw[: data.draw(st.integers(0, len(raw) - 1))]


def _inflated(content: dict[str, bytes], data) -> bytes:
    """A small zip bomb: one member replaced by up to 8 MiB of one byte, every member deflated (issue 28)."""
    name = data.draw(st.sampled_from(sorted(content)))
    content[name] = bytes([data.draw(st.sampled_from([0, 0x20, 0x30]))]) * data.draw(st.integers(0, 2**23))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for member, raw in content.items():
            zf.writestr(member, raw)
    return buf.getvalue()


def _model_file(saved, data) -> bytes:
    """A damaged or hostile model file, drawn from one of several families."""
    raw, content = saved["zip"], members(saved["zip"])
    kind = data.draw(st.sampled_from(["bytes", "truncated", "flipped", "member", "json", "rng", "payload", "inflated"]))
    KINDS[f"model file: {kind}"] += 1
    if kind in ("bytes", "truncated"):
        return _raw_damage(raw, kind, data)
    if kind == "inflated":
        return _inflated(content, data)
    if kind == "flipped":
        i = data.draw(st.integers(0, len(raw) - 1))
        return raw[:i] + bytes([raw[i] ^ data.draw(st.integers(1, 255))]) + raw[i + 1 :]
    if kind == "member":  # a member missing, extra or replaced by random bytes
        name = data.draw(st.sampled_from([*content, "extra.bin"]))
        if data.draw(st.booleans()):
            content.pop(name, None)
        else:
            content[name] = data.draw(st.binary(max_size=64))
        return zipped(content)
    if kind in ("json", "rng"):
        member = "data.json" if kind == "json" else "rng_states.json"
        content[member] = _mutated_json(content[member], data, data.draw(st.booleans()))
        return zipped(content)
    name = data.draw(st.sampled_from([*content, "resume.pkl"]))
    content[name] = data.draw(st.sampled_from(payloads(saved["marker"])))
    return zipped(content)


@settings(PROPERTY, max_examples=200)
@given(data=st.data())
def test_property_model_files(saved, data):
    path = _drawn_file(saved, "model files", _model_file, data)
    with_env = data.draw(st.booleans())
    before = global_rng()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # an edited env record may warn; that is allowed
            model = QMIX.load(path, env=CoordinationGame() if with_env else None)
    except DOCUMENTED as e:
        KINDS["model file: refused"] += 1
        assert str(path) in str(e) or "must be" in str(e) or "do not match" in str(e)
        assert global_rng() == before
    else:
        KINDS["model file: accepted"] += 1
        obs = {"obs": np.eye(2, dtype=np.float32)}
        model.predict(obs, deterministic=True)  # an accepted file gives a working model
    assert not os.path.exists(saved["marker"])


def _buffer_file(saved, data) -> bytes:
    raw, content = saved["buffer"], members(saved["buffer"])
    kind = data.draw(st.sampled_from(["bytes", "truncated", "member", "meta", "array", "payload", "inflated"]))
    KINDS[f"buffer file: {kind}"] += 1
    if kind in ("bytes", "truncated"):
        return _raw_damage(raw, kind, data)
    if kind == "inflated":
        return _inflated(content, data)
    name = data.draw(st.sampled_from(sorted(content) if kind in ("member", "payload") else sorted(content)[:-1]))
    if kind == "member":
        content.pop(name) if data.draw(st.booleans()) else content.__setitem__(name, data.draw(st.binary(max_size=64)))
        return zipped(content)
    if kind == "meta":
        meta = str(np.load(io.BytesIO(content["meta.npy"]), allow_pickle=False))
        content["meta.npy"] = files.npy_bytes(np.array(_mutated_json(meta.encode(), data, False).decode()))
        return zipped(content)
    if kind == "array":  # another dtype, shape or values
        array = np.load(io.BytesIO(content[name]), allow_pickle=False)
        change = data.draw(st.sampled_from(["dtype", "shape", "value"]))
        if change == "dtype":
            array = array.astype(data.draw(st.sampled_from([np.float64, np.int32, np.int8, np.bool_])))
        elif change == "shape":
            array = array.reshape(-1)[: data.draw(st.integers(0, max(array.size - 1, 0)))]
        elif array.size:
            array = array.copy()
            bad = {"f": [np.nan, np.inf, -1.0, 7.0], "i": [-1, 7, 127], "b": [True]}[array.dtype.kind]
            array.flat[0] = data.draw(st.sampled_from(bad))
        content[name] = files.npy_bytes(array)
        return zipped(content)
    content[name] = data.draw(st.sampled_from(payloads(saved["marker"])))
    return zipped(content)


@settings(PROPERTY, max_examples=150)
@given(data=st.data())
def test_property_buffer_files(saved, data):
    model, path = saved["model"], _drawn_file(saved, "buffer files", _buffer_file, data)
    buffer = model.replay_buffer
    before = ([id(e) for e in buffer.episodes], buffer.pos, buffer.rng.bit_generator.state)
    try:
        model.load_replay_buffer(path)
    except DOCUMENTED as e:
        KINDS["buffer file: refused"] += 1
        assert str(path) in str(e)
        assert ([id(e) for e in buffer.episodes], buffer.pos, buffer.rng.bit_generator.state) == before
    else:
        KINDS["buffer file: accepted"] += 1
        model.train()  # an accepted buffer trains
    assert not os.path.exists(saved["marker"])


@PROPERTY
@given(total=WILD, log_interval=WILD, callback=st.one_of(st.none(), WILD, st.lists(WILD, max_size=2)))
def test_property_learn_arguments(saved, total, log_interval, callback):
    CASES["learn"] += 1
    model = saved["model"]
    steps, updates = model.num_timesteps, model.n_updates
    if isinstance(total, int | np.integer) and not isinstance(total, bool) and total > 12:
        total = 12  # a valid total, kept short
    try:
        model.learn(total, callback=callback, log_interval=log_interval, reset_num_timesteps=False)
    except (TypeError, ValueError) as e:
        assert "total_timesteps" in str(e) or "log_interval" in str(e) or "callback" in str(e)
        assert (model.num_timesteps, model.n_updates) == (steps, updates)
    else:
        assert model.num_timesteps >= steps + total


def test_zz_case_count():
    """Prints how many cases the property tests generated (run with ``-s`` to see it)."""
    total = sum(CASES.values())
    print(f"\nhypothesis cases generated: {total} {dict(sorted(CASES.items()))}; files: {dict(sorted(KINDS.items()))}")
    if len(CASES) == 5:  # the whole file ran
        assert total >= 400 and KINDS["model file: refused"] and KINDS["buffer file: refused"]
