"""Issue 28, the algorithm side: every constructor argument of every algorithm is type-checked (and so is what a
model file's ``data.json`` holds), a CUDA device must exist, ``learn``'s callback is checked up front, and a zip
member is never inflated beyond its cap.

The property test draws wild values for every constructor argument of every algorithm (the names
the command line takes, :func:`caid_algo.experiment.cli.hyperparam_names`): each is refused with
an error that names the argument, or accepted only where it is of the annotated kind.
"""

from __future__ import annotations

import inspect
import io
import json
import tracemalloc
import typing
import zipfile
from typing import Any

import numpy as np
import pytest
import torch
from coordination_game import CoordinationGame
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback

import caid_algo
from caid_algo import CAID, QMIX
from caid_algo.common import files
from caid_algo.common.files import ModelFileError
from caid_algo.common.model_file import MEMBER_LIMITS
from caid_algo.experiment.cli import hyperparam_names
from caid_algo.experiment.spec import ALGOS

SMALL = {"n_envs": 1, "batch_size": 2, "buffer_size": 8, "target_update_interval": 2, "seed": 0}
NO_CUDA = not torch.cuda.is_available()
BOMB = 40 * 2**20  # what a zip bomb's member inflates to (the issue's: 1.5 GB; any size over the cap will do)


def game() -> CoordinationGame:
    return CoordinationGame()


def members(raw: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(raw)) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def deflated(content: dict[str, bytes]) -> bytes:
    """A zip of ``content``, every member deflated at the highest level (how a zip bomb packs its bytes)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as zf:
        for name, data in content.items():
            zf.writestr(name, data)
    return buf.getvalue()


@pytest.fixture(scope="module")
def saved_caid(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    folder = tmp_path_factory.mktemp("caid")
    model = CAID(game, policy_kwargs={"caid_d_model": 8, "caid_n_heads": 2, "caid_n_layers": 1}, **SMALL)
    model.learn(10)
    model.save(folder / "model.zip")
    model.save_replay_buffer(folder / "buffer.npz")
    return {"folder": folder, "zip": (folder / "model.zip").read_bytes(),
            "buffer": (folder / "buffer.npz").read_bytes()}  # fmt: skip


# ---------------------------------------------------------------------- CAID's modes, mistyped
BAD_CAID = [
    ({"contextual_state": "no"}, TypeError, r"contextual_state must be True or False, got 'no' \(str\)"),
    ({"contextual_state": 1}, TypeError, r"contextual_state must be True or False, got 1 \(int\)"),
    ({"contextual_state": None}, TypeError, "contextual_state must be True or False, got None"),
    ({"mixer": ["qmix"]}, ValueError, r"mixer must be one of \['qmix', 'qplex', 'vdn'\], got \['qmix'\] \(list\)"),
    ({"mixer": "QMIX"}, ValueError, r"mixer must be one of \['qmix', 'qplex', 'vdn'\], got 'QMIX'$"),
    ({"identities": None}, ValueError, r"identities must be one of \[.*'sampled'\], got None \(NoneType\)"),
    ({"regulator_init": {"unit"}}, ValueError, r"regulator_init must be one of \['default', 'unit'\], got \{'unit'\}"),
    ({"target_identities": b"sampled"}, ValueError, r"target_identities must be one of .*, got b'sampled' \(bytes\)"),
]  # fmt: skip


@pytest.mark.parametrize(("kwargs", "error", "message"), BAD_CAID, ids=[str(k) for k, _, _ in BAD_CAID])
def test_caid_modes_are_checked(kwargs: dict[str, Any], error: type[Exception], message: str) -> None:
    with pytest.raises(error, match=message):
        CAID(game, **SMALL, **kwargs)


def test_caid_modes_accepted_as_plain_values() -> None:
    model = CAID(game, contextual_state=np.bool_(False), identities="index", **SMALL)
    assert model.hparams["contextual_state"] is False and type(model.contextual_state) is bool


def _with_data(raw: bytes, edit: Any) -> bytes:
    content = members(raw)
    data = json.loads(content["data.json"])
    edit(data)
    content["data.json"] = json.dumps(data).encode()
    return deflated(content)


DATA_EDITS = [
    ("contextual_state 'no'", lambda d: d["hparams"].update(contextual_state="no"),
     "contextual_state must be True or False, got 'no'"),
    ("mixer list", lambda d: d["hparams"].update(mixer=["qmix"]), r"mixer must be one of .*got \['qmix'\]"),
    ("env id number", lambda d: d["env"].update(id=5), r"data.json env must be null or \{'id': str or null"),
    ("env kwargs list", lambda d: d["env"].update(kwargs=[1]), "data.json env must be null or"),
    ("env unknown key", lambda d: d["env"].update(extra=1), "data.json env must be null or"),
    ("versions", lambda d: d.update(versions={"torch": 2}), "data.json versions must map package names to version"),
]  # fmt: skip


@pytest.mark.parametrize(("case", "edit", "message"), DATA_EDITS, ids=[c for c, _, _ in DATA_EDITS])
def test_a_model_file_is_checked_by_the_same_rules(saved_caid: dict[str, Any], tmp_path: Any, case: str, edit: Any,
                                                   message: str) -> None:  # fmt: skip
    path = tmp_path / "edited.zip"
    path.write_bytes(_with_data(saved_caid["zip"], edit))
    with pytest.raises(ModelFileError, match=message):
        CAID.load(path)
    CAID.load(saved_caid["folder"] / "model.zip")  # the file as saved loads


# ---------------------------------------------------------------------- every argument of every algorithm
def _accepts(hint: Any, value: Any) -> bool:
    """Whether ``value`` is of the annotated kind (numbers as the checks take them: numpy's too, no bools)."""
    from cmarl_envs.core.checks import is_integer, is_real

    if typing.get_origin(hint) in (typing.Union, type(int | None)):
        return any(_accepts(h, value) for h in typing.get_args(hint))
    origin = typing.get_origin(hint) or hint
    if hint is type(None):
        return value is None
    if origin is bool:
        return isinstance(value, bool | np.bool_)
    if origin is int:
        return is_integer(value)
    if origin is float:
        return is_real(value)
    if origin is str:
        return isinstance(value, str)
    if origin is dict:
        return isinstance(value, dict)
    if origin is torch.device:
        return isinstance(value, torch.device)
    return True  # Any


def _hints(cls: type) -> dict[str, Any]:
    """The annotations of every constructor along ``cls``'s ``**kwargs`` chain, resolved."""
    out: dict[str, Any] = {}
    for klass in cls.__mro__:
        init = vars(klass).get("__init__")
        if init is None:
            continue
        module = inspect.getmodule(klass)
        names = {**vars(module), "EnvLike": Any, "JointDims": Any}
        for name, hint in typing.get_type_hints(init, globalns=names).items():
            out.setdefault(name, hint)
        if not any(p.kind is p.VAR_KEYWORD for p in inspect.signature(init).parameters.values()):
            return out
    return out


ARGUMENTS = [(algo, name) for algo in ALGOS for name in [*hyperparam_names(algo), "device"]]
WILD = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**40), 2**40), st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["no", "", "qmix", "mean", "sampled", "cuda", "rmsprop", "unit", "1"]), st.lists(st.just("qmix"),
    max_size=2), st.builds(np.int64, st.integers(-5, 10)), st.builds(np.float32, st.floats(-2, 2, width=32)),
    st.just({"rnn_hidden_dim": 8}), st.just(1j), st.just(np.bool_(True)), st.just(b"x"),
)  # fmt: skip


@settings(max_examples=300, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
@given(argument=st.sampled_from(ARGUMENTS), value=WILD)
def test_property_every_constructor_argument_is_type_checked(argument: tuple[str, str], value: Any) -> None:
    algo, name = argument
    cls = getattr(caid_algo, algo)
    small = {**SMALL, "learning_starts": 2, "off_batch_size": 2}  # RIIT's batches fit in what it stores first
    kwargs = {**{k: v for k, v in small.items() if k in hyperparam_names(algo) or k == "seed"}, name: value}
    if name == "n_envs" and isinstance(value, int | np.integer) and value > 4:
        return  # a valid but large number of envs would only be slow
    if name in ("buffer_size", "learning_starts") and isinstance(value, int | np.integer) and value > 2**20:
        return  # a valid but huge buffer would only be slow
    try:
        model = cls(game, **kwargs)
    except (TypeError, ValueError) as e:
        assert name in str(e), f"{algo}({name}={value!r}): {e}"
        return
    hint = _hints(cls)[name]
    assert _accepts(hint, value), f"{algo}({name}={value!r}) accepted, but {name} is {hint}"
    if name != "device":
        assert type(model.hparams[name]) in (bool, int, float, str, dict, type(None))  # saved as plain JSON


def test_every_algorithm_takes_its_bases_arguments() -> None:
    # the names the command line takes are those the constructor takes: CAID's own and QMIX's
    assert {"learning_rate", "batch_size", "buffer_size", "mixer", "contextual_state"} <= set(hyperparam_names("CAID"))
    for algo in ALGOS:
        names = hyperparam_names(algo)
        assert len(names) == len(set(names)) and "learning_rate" in names and "gamma" in names, algo
        assert not {"env", "seed", "device", "kwargs", "self", "hparams", "_dims"} & set(names), algo
    assert len(hyperparam_names("CAID")) == len(hyperparam_names("QMIX")) + 5


# ---------------------------------------------------------------------- devices
@pytest.mark.skipif(not NO_CUDA, reason="checks a machine without CUDA")
@pytest.mark.parametrize("device", ["cuda", "cuda:0", torch.device("cuda")], ids=str)
def test_cuda_without_cuda_is_refused(device: Any, saved_caid: dict[str, Any]) -> None:
    with pytest.raises(ValueError, match="device=.*cuda.*but this machine has no CUDA device.*pass 'auto'"):
        QMIX(game, device=device, **SMALL)
    with pytest.raises(ValueError, match="device=.*but this machine has no CUDA device"):
        CAID.load(saved_caid["folder"] / "model.zip", device=device)


def test_auto_and_cpu_devices_stay() -> None:
    assert QMIX(game, device="auto", **SMALL).device.type == ("cpu" if NO_CUDA else "cuda")
    assert QMIX(game, device=torch.device("cpu"), **SMALL).device.type == "cpu"


@pytest.mark.skipif(NO_CUDA, reason="needs a CUDA device")
def test_a_cuda_index_beyond_the_devices_is_refused() -> None:
    count = torch.cuda.device_count()
    with pytest.raises(ValueError, match=f"this machine has {count} CUDA device"):
        QMIX(game, device=f"cuda:{count}", **SMALL)
    assert QMIX(game, device="cuda", **SMALL).device.type == "cuda"


# ---------------------------------------------------------------------- learn's callback
class Counting(BaseCallback):
    def _on_step(self) -> bool:
        return True


@pytest.mark.parametrize(
    ("callback", "message"),
    [("bogus", r"callback must be None, a BaseCallback, a list of BaseCallback or a callable .*got 'bogus' \(str\)"),
     ([42], r"callback\[0\] must be a BaseCallback \(a list holds callbacks only\), got 42 \(int\)"),
     ([Counting(), "x"], r"callback\[1\] must be a BaseCallback"), (3.5, r"got 3\.5 \(float\)"),
     ((Counting(),), r"got \(<.*>,\) \(tuple\)")],
    ids=["str", "list of int", "list with a str", "float", "tuple"],
)  # fmt: skip
def test_learn_refuses_a_bad_callback_before_anything_changes(callback: Any, message: str) -> None:
    model = QMIX(game, **SMALL)
    model.learn(5)
    steps, rng = model.num_timesteps, model.rng.bit_generator.state
    with pytest.raises(TypeError, match=message):
        model.learn(5, callback=callback, reset_num_timesteps=False)
    assert model.num_timesteps == steps and model.rng.bit_generator.state == rng


def test_learn_takes_every_kind_of_callback_sb3_takes(tmp_path: Any) -> None:
    model = QMIX(game, **SMALL)
    seen: list[int] = []
    model.learn(5, callback=lambda local, glob: seen.append(1) is None)
    model.learn(5, callback=[Counting(), CheckpointCallback(1000, str(tmp_path))])
    model.learn(5, callback=Counting())
    model.learn(5, callback=None)
    assert seen


# ---------------------------------------------------------------------- zip members over their caps
def _bomb(saved: dict[str, Any], member: str, size: int, key: str = "zip") -> bytes:
    """The saved file with ``member`` replaced by ``size`` bytes of one character, deflated (about size / 1000)."""
    content = members(saved[key])
    content[member] = b" " * size
    return deflated(content)


def _peak_bytes(call: Any) -> int:
    tracemalloc.start()
    try:
        call()
    except ModelFileError:
        pass
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak


@pytest.mark.parametrize("member", ["data.json", "rng_states.json", "parameters.pt"])
def test_a_zip_bomb_member_is_refused_before_it_is_inflated(saved_caid: dict[str, Any], tmp_path: Any,
                                                            member: str) -> None:  # fmt: skip
    size = BOMB
    path = tmp_path / "bomb.zip"
    path.write_bytes(_bomb(saved_caid, member, size))
    with zipfile.ZipFile(path) as zf:
        assert zf.getinfo(member).compress_size < size // 500  # some 40 kB in the file
    with pytest.raises(ModelFileError, match=rf"member {member} declares {size:,} bytes, over its cap of .*refused "
                                             "before inflating it"):  # fmt: skip
        CAID.load(path)
    assert _peak_bytes(lambda: CAID.load(path)) < 4 * 2**20  # nothing near the declared size was allocated


def test_a_stored_json_member_over_its_own_cap_is_refused(saved_caid: dict[str, Any], tmp_path: Any) -> None:
    # stored, not compressed: the inflation cap lets it through, the member's own cap does not
    content = members(saved_caid["zip"])
    content["data.json"] = b" " * (MEMBER_LIMITS["data.json"] + 1)
    path = tmp_path / "big.zip"
    with path.open("wb") as f:
        files.write_zip(f, content)
    limit = MEMBER_LIMITS["data.json"]
    with pytest.raises(ModelFileError, match=f"data.json declares {limit + 1:,} bytes, over its cap of {limit:,}"):
        CAID.load(path)


def _lying(raw: bytes, member: str, declared: int) -> bytes:
    """``raw`` with ``member``'s declared size (in its central directory record and its local header) ``declared``."""
    out, name = bytearray(raw), member.encode()
    # each record: its signature, where its uncompressed-size field and its file name start
    for sig, size_at, name_at in ((b"PK\x01\x02", 24, 46), (b"PK\x03\x04", 22, 30)):
        at = raw.find(sig)
        while at != -1:
            if raw[at + name_at : at + name_at + len(name)] == name:
                out[at + size_at : at + size_at + 4] = declared.to_bytes(4, "little")
            at = raw.find(sig, at + 4)
    return bytes(out)


def test_a_member_that_lies_about_its_size_stops_at_the_cap(saved_caid: dict[str, Any], tmp_path: Any) -> None:
    path = tmp_path / "lying.zip"
    path.write_bytes(_lying(_bomb(saved_caid, "data.json", BOMB), "data.json", 1000))
    with pytest.raises(ModelFileError, match=r"member data.json (inflates past|cannot be read)"):
        CAID.load(path)
    assert _peak_bytes(lambda: CAID.load(path)) < 4 * 2**20


@pytest.mark.parametrize("member", ["meta.npy", "ep0.obs.npy"])
def test_a_zip_bomb_in_a_replay_buffer_file_is_refused(saved_caid: dict[str, Any], tmp_path: Any,
                                                       member: str) -> None:  # fmt: skip
    path = tmp_path / "bomb.npz"
    path.write_bytes(_bomb(saved_caid, member, BOMB, key="buffer"))
    model = CAID.load(saved_caid["folder"] / "model.zip", env=game)
    with pytest.raises(ModelFileError, match=rf"member {member} declares {BOMB:,} bytes, over its cap"):
        model.load_replay_buffer(path)
    assert _peak_bytes(lambda: model.load_replay_buffer(path)) < 4 * 2**20


def test_a_deflated_model_file_within_the_caps_still_loads(saved_caid: dict[str, Any], tmp_path: Any) -> None:
    path = tmp_path / "rezipped.zip"
    path.write_bytes(deflated(members(saved_caid["zip"])))  # a user who zipped the members again, compressed
    loaded = CAID.load(path)
    assert loaded.hparams == CAID.load(saved_caid["folder"] / "model.zip").hparams
