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

from torchrl.envs import ActionMask, TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402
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
