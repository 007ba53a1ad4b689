"""RODE: action representations, k-means role action spaces, the role selector held for c steps, role masks,
learning, save/load with the clustering."""

import json
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch
from coordination_game import CoordinationGame

import cmarl_envs
from caid_algo.common.files import ModelFileError
from caid_algo.rode import RODE, RODE_DEFAULTS, ActionRepresentation, kmeans, role_action_mask, role_action_spaces
from caid_algo.rode.action_repr import other_agents
from caid_algo.rode.clustering import action_roles
from caid_algo.rode.role_agent import RolePolicies
from caid_algo.rode.segments import role_segments

SMALL = {"n_envs": 2, "batch_size": 2, "buffer_size": 8, "target_update_interval": 2}
FAST = {"n_envs": 4, "batch_size": 32, "buffer_size": 500, "exploration_steps": 1000, "target_update_interval": 20,
        "learning_rate": 3e-3}  # fmt: skip
RANDOM_RETURN, OPTIMAL_RETURN = 5 / 9, 5.0  # the coordination game (see test_learning.py)


def joint_venv(n=3):
    return gym.vector.SyncVectorEnv([lambda: cmarl_envs.wrappers.JointAgentEnv(CoordinationGame())] * n)


def test_defaults_are_the_authors():
    assert RODE_DEFAULTS == {"n_role_clusters": 5, "role_interval": 5, "action_latent_dim": 20,
                             "state_latent_dim": 32, "role_action_spaces_update_start": 50_000}  # fmt: skip
    model = RODE(lambda: CoordinationGame(), seed=0, **SMALL)
    assert model.n_roles == 3 and model.hparams["n_role_clusters"] is None  # None: the authors' 5, capped at 3 actions
    assert model.agent.role_interval == 5 and model.agent.hidden_dim == 2 * 64 + 2
    assert model.online["action_model"].action_encoder[-1].out_features == 20
    assert not model.clustered and torch.equal(model.role_action_spaces, torch.ones(3, 3))
    assert model.learning_rate == 1e-3 and model.td_lambda == 0.6 and model.batch_size == 2  # Table 2 + SMALL


def test_kmeans_recovers_obvious_clusters():
    rng = np.random.default_rng(0)
    centres = np.array([[5.0, 0, 0, 0], [0, 5.0, 0, 0], [0, 0, 0, -5.0]])
    truth = rng.permutation(np.repeat(np.arange(3), [4, 2, 3]))  # 9 actions in groups of 4, 2 and 3
    points = centres[truth] + 0.1 * rng.standard_normal((9, 4))
    labels = kmeans(points, 3)
    assert labels.dtype == np.int64 and set(labels) == {0, 1, 2}
    for c in range(3):  # each true group is one cluster, and each cluster one group
        assert len(set(labels[truth == c])) == 1
    assert len({labels[truth == c][0] for c in range(3)}) == 3
    assert labels[0] == 0 and np.array_equal(labels, kmeans(points, 3))  # numbered by first appearance, deterministic
    assert set(kmeans(points, 1)) == {0} and len(set(kmeans(points, 9))) == 9
    assert set(kmeans(np.zeros((4, 2)), 2)) == {0, 1}  # identical points: still k non-empty clusters
    with pytest.raises(ValueError, match=r"k must be in \[1, 9\].*got 10"):
        kmeans(points, 10)


def test_role_action_spaces_partition_the_actions():
    labels = np.array([2, 0, 0, 1, 2, 1])
    spaces = role_action_spaces(labels, 3)
    assert spaces.shape == (3, 6)
    torch.testing.assert_close(spaces.sum(0), torch.ones(6))  # every action in exactly one role
    assert torch.equal(action_roles(spaces), torch.as_tensor(labels))
    assert torch.equal(spaces[0], torch.tensor([0.0, 1, 1, 0, 0, 0]))


def test_role_mask_outside_the_role_and_the_env_mask_and_the_fallback():
    spaces = torch.tensor([[1.0, 1, 0, 0], [0, 0, 1, 1]])
    roles = torch.tensor([[0, 1, 0]])  # [B=1, n=3]
    env_mask = torch.tensor([[[1, 0, 1, 1], [1, 1, 0, 1], [0, 0, 1, 1]]], dtype=torch.int8)
    allowed = role_action_mask(spaces, roles, env_mask)
    assert allowed.tolist() == [[[True, False, False, False],  # role 0's actions the env allows
                                 [False, False, False, True],  # role 1's
                                 [False, False, True, True]]]  # role 0 has none allowed: the env's mask  # fmt: skip


def _clustered_model(labels, **kwargs):
    """A model on the coordination game whose role action spaces are set by hand (as the clustering would)."""
    model = RODE(lambda: CoordinationGame(), seed=0, **{**SMALL, **kwargs})
    spaces = role_action_spaces(np.asarray(labels), model.n_roles)
    model.agent.policies.spaces.copy_(spaces)
    model.agent.clustered_at.fill_(0)
    return model


def test_role_policy_acts_only_within_its_role_and_the_env_mask():
    model = _clustered_model([0, 1, 1], n_role_clusters=2, role_interval=1)
    b = 64
    mask = np.ones((b, 2, 3), np.int8)
    mask[:, 1, 0] = 0  # agent 1 may never take action 0
    obs = {"obs": np.tile(np.eye(2, dtype=np.float32)[0], (b, 2, 1)), "action_mask": mask}
    hidden = model.agent.init_hidden(b, 2)
    last = torch.full((b, 2), -1)
    for epsilon in (0.0, 1.0):
        actions, state = model._act(obs, hidden, last, epsilon)
        roles = model.agent.unpack(state)[2].numpy()
        spaces = model.role_action_spaces.numpy()
        inside = spaces[roles, actions] == 1  # within the role held
        allowed = mask[np.arange(b)[:, None], np.arange(2)[None], actions] == 1
        fallback = (spaces[roles] * mask).sum(-1) == 0  # agent 1 in role 0: none of its actions is allowed
        assert np.all(allowed) and np.all(inside | fallback)
        assert np.all(actions[fallback[:, 1], 1] != 0)  # the fallback keeps to the env's mask
    assert fallback[:, 1].any() and (roles == 1).any()  # epsilon = 1 drew both roles
    # the greedy Q of the role policy is -inf outside its allowed actions
    allowed = role_action_mask(model.agent.policies.spaces, torch.as_tensor(roles), torch.as_tensor(mask))
    q = model.agent.policies.q_values(model.agent.unpack(state)[0], torch.as_tensor(roles))
    greedy = q.masked_fill(~allowed, -torch.inf).argmax(-1)
    assert allowed.gather(-1, greedy[..., None]).all()


def test_role_is_one_per_agent_held_for_c_steps():
    model = _clustered_model([0, 1, 2], role_interval=3)
    venv = joint_venv(4)
    obs, _ = venv.reset(seed=1)
    state, roles, changed = None, [], []
    for t in range(7):  # epsilon 1: a fresh uniform role at every choice, so a hold is visible
        _, state = model.predict(obs, state, episode_start=np.full(4, t == 0))
        _, _, role, phase = model.agent.unpack(torch.as_tensor(state[0]))
        assert role.shape == (4, 2) and role.dtype == torch.long and ((role >= 0) & (role < 3)).all()
        assert (phase == (t + 1) % 3).all()
        if roles:
            changed.append(bool((role != roles[-1]).any()))
        roles.append(role)
    assert changed == [False, False, True, False, False, True]  # re-selected at t = 3 and 6 only
    # an episode start resets the state: the role is chosen again at once
    _, restarted = model.predict(obs, state, episode_start=np.ones(4, bool))
    assert (model.agent.unpack(torch.as_tensor(restarted[0]))[3] == 1).all()


def test_forward_model_shapes_inputs_and_padding():
    assert other_agents(3).tolist() == [[1, 2], [0, 2], [0, 1]] and other_agents(1).shape == (1, 0)
    torch.manual_seed(0)
    model = ActionRepresentation(obs_dim=5, n_actions=4, n_agents=3, action_latent_dim=6, state_latent_dim=8)
    assert model().shape == (4, 6)  # z_a for every action
    obs, actions = torch.randn(2, 7, 3, 5), torch.randint(0, 4, (2, 7, 3))
    next_obs, r = model.predict(obs, actions)
    assert next_obs.shape == (2, 7, 3, 5) and r.shape == (2, 7, 3, 1)
    other = actions.clone()
    other[..., 0] = (actions[..., 0] + 1) % 4  # agent 0's action reaches agent 0 (z) and the others (a_{-i})
    moved = (model.predict(obs, other)[0] - next_obs).abs().sum((0, 1, 3))
    assert (moved > 0).all()
    rewards, mask = torch.randn(2, 7, 1), torch.ones(2, 7, 1)
    mask[1, 4:] = 0  # episode 1 has 4 transitions
    loss, obs_loss, r_loss = model.loss(obs, actions, torch.randn(2, 7, 3, 5), rewards, mask)
    garbage = torch.randn(2, 7, 3, 5) * 100
    targets = torch.randn(2, 7, 3, 5)
    garbage[mask[..., 0] > 0] = targets[mask[..., 0] > 0]
    a = model.loss(obs, actions, targets, rewards, mask)[0]
    b = model.loss(obs, actions, garbage, rewards, mask)[0]
    torch.testing.assert_close(a, b)  # padding is left out
    torch.testing.assert_close(loss, obs_loss + 10 * r_loss)


def test_role_segments_sum_c_rewards_and_bootstrap_at_the_next_choice():
    # episode 0: 7 steps, truncated; episode 1: 4 steps, terminated at step 3; c = 3, T = 7
    rewards = torch.arange(1.0, 8.0).reshape(1, 7, 1).repeat(2, 1, 1)
    mask, terminated = torch.ones(2, 7, 1), torch.zeros(2, 7, 1)
    mask[1, 4:] = 0
    terminated[1, 3] = 1
    rewards[1, 4:] = 100.0  # padding: never counted
    seg = role_segments(rewards, terminated, mask, 3)
    assert seg.rewards[..., 0].tolist() == [[6.0, 15.0, 7.0], [6.0, 4.0, 0.0]]
    assert seg.terminated[..., 0].tolist() == [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    assert seg.mask[..., 0].tolist() == [[1.0, 1.0, 1.0], [1.0, 1.0, 0.0]]
    assert seg.start.tolist() == [[0, 3, 6], [0, 3, 6]]
    assert seg.after.tolist() == [[3, 6, 7], [3, 4, 4]]  # the next choice, else the final observation


def test_role_heads_are_dot_products_with_the_action_representations():
    torch.manual_seed(0)
    policies = RolePolicies(input_dim=5, hidden_dim=8, n_actions=4, n_roles=3, action_latent_dim=6)
    policies.action_repr.copy_(torch.randn(4, 6))
    h, roles = torch.randn(2, 3, 8), torch.tensor([[0, 1, 2], [2, 2, 0]])
    q = policies.q_values(h, roles)
    w, bias = policies.heads.weight.reshape(3, 6, 8), policies.heads.bias.reshape(3, 6)
    for b in range(2):
        for i in range(3):
            r = roles[b, i]
            torch.testing.assert_close(q[b, i], policies.action_repr @ (w[r] @ h[b, i] + bias[r]))


def test_clustering_once_after_the_start_then_frozen_representations():
    model = RODE(lambda: CoordinationGame(), seed=2, role_action_spaces_update_start=150, **SMALL)
    model.learn(100)
    assert not model.clustered and model.exploration_rate < 1.0
    model.learn(100, reset_num_timesteps=False)
    assert model.clustered and 150 < int(model.agent.clustered_at) <= 200
    spaces, z = model.role_action_spaces, model.agent.policies.action_repr
    torch.testing.assert_close(spaces.sum(0), torch.ones(3))  # a partition into 3 roles (3 actions)
    torch.testing.assert_close(model.agent.selector.role_latent, spaces @ z / spaces.sum(-1, keepdim=True))
    torch.testing.assert_close(z, model.online["action_model"]().detach())
    target = model.target["agent"]
    assert torch.equal(target.policies.spaces, spaces) and torch.equal(
        target.selector.role_latent, model.agent.selector.role_latent
    )
    # the exploration anneal restarted at the clustering (the authors' epsilon reset)
    since = model.num_timesteps - int(model.agent.clustered_at)
    assert model.exploration_rate == pytest.approx(1.0 - 0.95 * since / 50_000)
    frozen = [p.clone() for p in model.online["action_model"].parameters()]
    stats = model.train()
    assert "pred_obs_loss" not in stats and np.isfinite(stats["role_loss"])
    assert all(torch.equal(p, q) for p, q in zip(frozen, model.online["action_model"].parameters()))
    model.learn(100, reset_num_timesteps=False)
    assert torch.equal(model.role_action_spaces, spaces)  # never redone


def test_beats_random_on_contextual_coordination():
    # c = 2 (not 5): with c equal to the 5-step episode a role is chosen once per episode, and the final
    # observation it bootstraps from is never itself a training target (docs/baselines/rode.md)
    model = RODE(lambda: CoordinationGame(), seed=0, role_interval=2, role_action_spaces_update_start=1000, **FAST)
    model.learn(4000)
    assert model.clustered
    result = model.evaluate(20, seed=100)
    assert result["return_mean"] >= 0.8 * OPTIMAL_RETURN > 4 * RANDOM_RETURN
    assert result["success_mean"] >= 0.8


@pytest.mark.expensive
@pytest.mark.parametrize("seed", [1, 2])
def test_beats_random_over_seeds(seed):
    model = RODE(lambda: CoordinationGame(), seed=seed, role_interval=2, role_action_spaces_update_start=1000, **FAST)
    model.learn(4000)
    assert model.evaluate(40, seed=200)["return_mean"] >= 0.7 * OPTIMAL_RETURN > 6 * RANDOM_RETURN


def test_save_load_round_trip_with_the_clustering(tmp_path):
    # test_algorithm_contract.py checks predictions (through role choices), networks, counters; here the clustering
    model = RODE(lambda: CoordinationGame(), seed=1, role_interval=2, role_action_spaces_update_start=30, **SMALL)
    model.learn(80)
    assert model.clustered
    model.save(tmp_path / "model")
    loaded = RODE.load(tmp_path / "model.zip")
    assert loaded.clustered and torch.equal(loaded.role_action_spaces, model.role_action_spaces)
    assert int(loaded.agent.clustered_at) == int(model.agent.clustered_at)
    assert loaded.exploration_rate == model.exploration_rate
    for part in ("online", "target"):
        saved = getattr(loaded, part).state_dict()
        assert {"agent.policies.spaces", "agent.selector.role_latent", "agent.clustered_at"} <= set(saved)


def _rewrite_data(src, dst, **changes):
    with zipfile.ZipFile(src) as zf:
        content = {name: zf.read(name) for name in zf.namelist()}
    data = json.loads(content["data.json"])
    data["format_version"] = changes.pop("format_version", data["format_version"])
    data["hparams"].update(changes)
    content["data.json"] = json.dumps(data).encode()
    with zipfile.ZipFile(dst, "w") as zf:
        for name, blob in content.items():
            zf.writestr(name, blob)


def test_format_2_files_load_with_the_roles_they_trained_with(tmp_path):
    # before the refusal RODE saved n_role_clusters=5 (the old default) on 3-action envs and ran 3 roles
    model = RODE(lambda: CoordinationGame(), seed=1, role_interval=2, role_action_spaces_update_start=30, **SMALL)
    model.learn(80)
    model.save(tmp_path / "model")
    _rewrite_data(tmp_path / "model.zip", tmp_path / "old.zip", format_version=2, n_role_clusters=5)
    old = RODE.load(tmp_path / "old.zip")
    assert old.n_roles == model.n_roles == 3 and old.hparams["n_role_clusters"] == 3
    assert torch.equal(old.role_action_spaces, model.role_action_spaces)
    obs = {"obs": np.random.default_rng(0).normal(size=(16, model.dims.n_agents, model.dims.obs_dim))}
    np.testing.assert_array_equal(old.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    # format 3 files were written by the refusing constructor: such a value there is damage, not history
    _rewrite_data(tmp_path / "model.zip", tmp_path / "bad.zip", n_role_clusters=5)
    with pytest.raises(ModelFileError, match=r"do not build a RODE: ValueError: n_role_clusters must be at most"):
        RODE.load(tmp_path / "bad.zip")


def test_helpful_errors():
    make = lambda: CoordinationGame()  # noqa: E731
    with pytest.raises(ValueError, match="n_role_clusters must be an integer >= 1, got 0"):
        RODE(make, n_role_clusters=0)
    with pytest.raises(ValueError, match=r"n_role_clusters must be at most the env's number of actions \(3;.*got 4"):
        RODE(make, n_role_clusters=4)  # k-means over 3 actions cannot make 4 roles; refused, not clipped to 3
    with pytest.raises(TypeError, match="role_interval"):
        RODE(make, role_interval=2.5)
    with pytest.raises(ValueError, match="role_action_spaces_update_start"):
        RODE(make, role_action_spaces_update_start=-1)
    with pytest.raises(ValueError, match="action_latent_dim"):
        RODE(make, action_latent_dim=0)
    with pytest.raises(ValueError, match="batch_size"):
        RODE(make, batch_size=0)
