"""Consumer: our native batched TorchRL env (``cmarl_envs.torchrl``, the ``interop`` extra)."""

from __future__ import annotations

import multiprocessing

import numpy as np
import pytest

_start_method = multiprocessing.get_start_method(allow_none=True)
torch = pytest.importorskip("torch")
torchrl = pytest.importorskip("torchrl")
# importing torchrl sets the process-wide start method to "spawn"; the rest of the suite expects the default
multiprocessing.set_start_method(_start_method, force=True)

from torchrl.envs import ActionMask, EnvBase, TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs, step_mdp  # noqa: E402
from torchrl.modules import MaskedCategorical  # noqa: E402

import cmarl_envs  # noqa: E402
from cmarl_envs.core.registry import make_vector  # noqa: E402
from cmarl_envs.torchrl import NativeTorchRLEnv, make_torchrl_env  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")
BATCHED = cmarl_envs.list_envs("physics") + [f"{r}_5_vs_5" for r in ("protoss", "terran", "zerg")]


def _first_legal(mask: np.ndarray) -> np.ndarray:
    return mask.argmax(-1)


@pytest.mark.parametrize("name", BATCHED)
def test_specs_pass_at_several_batch_sizes(name):
    for num_envs in (None, 1, 5):
        env = NativeTorchRLEnv(name, num_envs, seed=0, max_cycles=4)
        check_env_specs(env, seed=0)  # 4-step episodes: the check's rollout crosses a reset
        td = env.rollout(9, break_when_any_done=False)
        assert td.batch_size == ((9,) if num_envs is None else (num_envs, 9))
        assert td["next", "done"].any(), "episodes ended and were reset inside the rollout"
        env.close()


def test_continuous_actions_and_layout():
    env = make_torchrl_env("balance", 3, seed=0, continuous_actions=True)
    check_env_specs(env, seed=0)
    td = env.rollout(3)
    assert td["agents", "action"].shape == (3, 3, 4, 2)
    assert td["next", "agents", "reward"].shape == (3, 3, 4, 1)
    assert td["next", "state"].shape[:2] == (3, 3)
    assert set(env.group_map) == {"agents"} and len(env.group_map["agents"]) == 4
    assert "action_mask" not in td["agents"].keys()


def test_same_seed_same_episodes_as_gymnasium_and_pettingzoo():
    name, B, seed, T = "protoss_5_vs_5", 3, 7, 6
    env = NativeTorchRLEnv(name, B, seed=seed, max_cycles=T)
    vec = make_vector(name, num_envs=B, max_cycles=T)
    obs, _ = vec.reset(seed=seed)
    pz = [cmarl_envs.make(name, max_cycles=T) for _ in range(B)]
    pz_obs = [p.reset(seed=seed + i)[0] for i, p in enumerate(pz)]
    td = env.reset()
    for _ in range(T):
        np.testing.assert_array_equal(td["agents", "observation"].numpy(), obs["obs"])
        np.testing.assert_array_equal(td["state"].numpy(), obs["state"])
        for i in range(B):
            np.testing.assert_array_equal(td["agents", "observation"][i].numpy(), np.stack(list(pz_obs[i].values())))
        actions = _first_legal(obs["action_mask"])
        td["agents", "action"] = torch.as_tensor(actions)
        td = env.step(td)["next"]
        obs, reward, term, trunc, info = vec.step(actions)
        np.testing.assert_array_equal(td["agents", "reward"][:, 0, 0].numpy(), reward.astype(np.float32))
        np.testing.assert_array_equal(td["done"][:, 0].numpy(), term | trunc)
        for i, p in enumerate(pz):
            pz_obs[i] = p.step({a: actions[i, k] for k, a in enumerate(p.possible_agents)})[0]
    assert td["done"].all(), "every episode ends at max_cycles"
    np.testing.assert_array_equal(td["episode", "return"][:, 0].numpy(), info["cmarl_episode"]["return"])
    np.testing.assert_array_equal(td["episode", "length"][:, 0].numpy(), np.full(B, T))


def test_partial_reset_leaves_the_other_envs_running():
    env = NativeTorchRLEnv("balance", 4, seed=1, max_cycles=50)
    td = env.reset()
    td["agents", "action"] = env.full_action_spec["agents", "action"].rand()
    td = env.step(td)["next"]
    before = td["agents", "observation"].clone()
    contexts = [dict(c) for c in env.vector_env.engine.contexts]
    # TorchRL resets from the running tensordict: entries of envs it does not reset come from it
    after = env.reset(td.set("_reset", torch.tensor([[False], [True], [False], [False]])))
    changed = (after["agents", "observation"] != before).flatten(1).any(-1)
    assert changed.tolist() == [False, True, False, False]
    assert env.vector_env.engine.steps.tolist() == [1, 0, 1, 1]
    new = env.vector_env.engine.contexts
    assert [new[b] == contexts[b] for b in range(4)] == [True, False, True, True]
    ctx = after["context", "package_mass"][:, 0].numpy()
    np.testing.assert_allclose(ctx, [c["package_mass"] for c in new], rtol=1e-6)


@pytest.mark.parametrize("num_envs", [1, 16])
def test_random_masked_rollout_never_picks_a_masked_action(num_envs):
    env = make_torchrl_env("zerg_5_vs_5", num_envs, seed=3, max_cycles=10)  # masked_actions="raise": it would raise
    td = env.rollout(30, break_when_any_done=False)
    mask, action = td["agents", "action_mask"], td["agents", "action"]
    assert not mask.all(), "the masks forbid something"
    assert mask.gather(-1, action.unsqueeze(-1)).all()


def test_action_mask_transform_and_masked_categorical():
    env = TransformedEnv(
        make_torchrl_env("terran_5_vs_5", 8, seed=0, max_cycles=10),
        ActionMask(("agents", "action"), ("agents", "action_mask")),
    )
    td = env.rollout(12, break_when_any_done=False)
    assert td["agents", "action_mask"].gather(-1, td["agents", "action"].unsqueeze(-1)).all()

    def policy(td):
        mask = td["agents", "action_mask"]
        dist = MaskedCategorical(logits=torch.randn(mask.shape), mask=mask)
        td["agents", "action"] = dist.sample()
        return td

    td = env.rollout(12, policy=policy, break_when_any_done=False)
    assert td["agents", "action_mask"].gather(-1, td["agents", "action"].unsqueeze(-1)).all()


def _byte_bounds(x):
    a = x.detach().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
    bounds = getattr(np, "byte_bounds", None) or np.lib.array_utils.byte_bounds  # numpy 2 moved it
    return bounds(a)


@pytest.mark.parametrize("name", ["dispersion", "zerg_5_vs_5"])
@pytest.mark.parametrize("num_envs", [None, 3])
def test_step_tensors_have_memory_of_their_own(name, num_envs):
    """No returned tensor shares memory with another (of any step), with the spec's mask or with the engine's arrays."""
    env = NativeTorchRLEnv(name, num_envs, seed=0, max_cycles=3)
    vec, engine_arrays = env.vector_env, []
    step = vec.step

    def recording_step(actions):
        obs, reward, terminated, truncated, info = out = step(actions)
        engine_arrays.extend([*obs.values(), reward, terminated, truncated, info["individual_reward"]])
        engine_arrays.extend(info.get("cmarl_episode", {}).values())
        return out

    vec.step = recording_step
    td, kept = env.reset(), []
    kept.extend(td.values(True, True))
    for _ in range(5):  # episodes end at step 3 and restart
        td = env.rand_step(td)
        kept.extend(td["next"].values(True, True))
        td = step_mdp(td)
    assert td["episode", "length"].eq(0).all() and kept, "the statistics of the step 3 endings were seen"
    spec_mask = env.full_action_spec["agents", "action"].mask
    spans = sorted(
        (*_byte_bounds(x), k)
        for k, x in enumerate([*kept, spec_mask])
        if x.numel()  # an empty tensor has no memory to share
    )
    for (_, hi, a), (lo, _, b) in zip(spans, spans[1:]):
        assert hi <= lo, f"returned tensors {a} and {b} share memory"
    for arr in engine_arrays:
        lo, hi = _byte_bounds(arr)
        assert all(h <= lo or hi <= l for l, h, _ in spans), "a returned tensor aliases an engine array"
    env.close()


@pytest.mark.parametrize("name", ["balance", "zerg_5_vs_5"])
@pytest.mark.parametrize("num_envs", [None, 1, 3])
def test_step_output_is_complete(name, num_envs):
    """EnvBase.step's completion pass (skipped by NativeTorchRLEnv._step_proc_data) would change nothing."""
    env = NativeTorchRLEnv(name, num_envs, seed=0, max_cycles=2)
    td = env.reset()
    for _ in range(3):  # the second step ends the episodes
        out = env._step(env.rand_action(td))
        completed = EnvBase._step_proc_data(env, out.clone())
        assert set(completed.keys(True, True)) == set(out.keys(True, True))
        assert completed.batch_size == out.batch_size
        for key, value in out.items(True, True):
            assert completed[key].shape == value.shape and completed[key].dtype == value.dtype, key
            assert torch.equal(completed[key], value), key
        td = step_mdp(td.set("next", out))
    env.close()


def test_checked_tensordicts_where_tensordict_lacks_its_unchecked_constructor(monkeypatch):
    """A tensordict without the private ``TensorDict._new_unsafe``: the same steps, through the checked one."""
    import cmarl_envs.torchrl.env as native

    def steps():
        env = NativeTorchRLEnv("zerg_5_vs_5", 3, seed=0, max_cycles=3)
        td, outs = env.reset(), []
        for _ in range(4):
            td["agents", "action"] = td["agents", "action_mask"].long().argmax(-1)
            out = env.step(td)
            outs.append(out["next"].clone())
            td = step_mdp(out)
        env.close()
        return outs

    unchecked = steps()
    monkeypatch.setattr(native, "_NEW_UNSAFE", None)
    checked = steps()
    for a, b in zip(unchecked, checked):
        assert a.batch_size == b.batch_size and a["agents"].batch_size == b["agents"].batch_size
        assert set(a.keys(True, True)) == set(b.keys(True, True))
        assert all(torch.equal(a[k], b[k]) for k in a.keys(True, True))


def test_spec_mask_follows_the_step_after_outside_changes():
    env = make_torchrl_env("protoss_5_vs_5", 2, seed=0, max_cycles=20)
    td = env.reset()
    spec = env.full_action_spec["agents", "action"]

    def legal_step(td):
        td["agents", "action"] = td["agents", "action_mask"].long().argmax(-1)  # the first legal action
        return step_mdp(env.step(td))

    spec.update_mask(None)  # replaced: the next step sets it again
    td = legal_step(td)
    assert torch.equal(spec.mask, td["agents", "action_mask"])
    spec.mask.fill_(True)  # changed in place: the next step sets it again
    td = legal_step(td)
    assert not td["agents", "action_mask"].all(), "some actions are masked"
    assert torch.equal(spec.mask, td["agents", "action_mask"])
    env.close()


def test_context_and_statistics_are_numeric():
    env = NativeTorchRLEnv("dispersion", 2, seed=0, max_cycles=3)
    td = env.rollout(3)
    eng = env.vector_env.engine
    a2e = td["context", "agent_to_entity"][:, 0].numpy()
    np.testing.assert_array_equal(a2e, [c["agent_to_entity"] for c in eng.contexts])
    assert td["next", "episode", "length"][:, -1, 0].tolist() == [3, 3]
    assert td["next", "episode", "length"][:, :-1].eq(0).all(), "statistics only where an episode ends"


def test_bad_arguments_name_themselves():
    with pytest.raises(ValueError, match="num_envs"):
        NativeTorchRLEnv("balance", 0)
    with pytest.raises(ValueError, match="unknown task"):
        NativeTorchRLEnv("balanse", 2)
    with pytest.raises(ValueError, match="one simulation per process"):
        NativeTorchRLEnv("traffic_grid3x4", 2, num_workers=1)
    with pytest.raises(TypeError, match="render_mode"):
        NativeTorchRLEnv("balance", 2, render_mode="rgb_array")
    with pytest.raises(TypeError, match="seed"):
        make_torchrl_env("balance", 2, seed=1.5)
    env = NativeTorchRLEnv("protoss_5_vs_5", 2)
    td = env.reset()
    td["agents", "action"] = (~td["agents", "action_mask"]).long().argmax(-1)  # a masked action
    with pytest.raises(ValueError, match="masked out"):
        env.step(td)


@pytest.mark.sumo
def test_traffic_batches_over_worker_processes():
    env = make_torchrl_env("traffic_grid3x4", 2, seed=0, max_cycles=3)  # sharded: one SUMO per worker process
    try:
        check_env_specs(env, seed=0)
        td = env.rollout(4, break_when_any_done=False)  # random actions under the masks
        assert td.batch_size == (2, 4)
        assert td["agents", "action_mask"].gather(-1, td["agents", "action"].unsqueeze(-1)).all()
        assert td["next", "episode", "length"][:, 2, 0].tolist() == [3, 3]
    finally:
        env.close()


def test_sharded_physics_steps_as_one_process():
    envs = [NativeTorchRLEnv("balance", 4, num_workers=w, seed=3, max_cycles=5) for w in (None, 2)]
    try:
        tds = [env.reset() for env in envs]
        actions = torch.as_tensor(np.random.default_rng(0).integers(0, 9, size=(7, 4, 4)))
        for t in range(7):
            for k, env in enumerate(envs):
                tds[k]["agents", "action"] = actions[t]
                tds[k] = env.step_and_maybe_reset(tds[k])[1]
            torch.testing.assert_close(tds[0]["agents", "observation"], tds[1]["agents", "observation"])
    finally:
        for env in envs:
            env.close()
