"""Dispersion: eating, the eaten flags, the clamp, and what each context feature changes."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test
from test_sharded_vector import first_difference, random_actions

import cmarl_envs
from cmarl_envs.core.engine import episode_stats
from cmarl_envs.core.vector import BatchedJointVectorEnv
from cmarl_envs.physics.dispersion import AGENT_RADIUS, DispersionTask

FOOD = {"food_x": [0.6, -0.5, -0.7, 0.3], "food_y": [0.5, 0.6, -0.4, -0.7]}


def _pinned(**overrides):
    ctx = {**FOOD, "agent_mass": 1.0, "drag": 0.25, "agent_force_scale": [1.0] * 4}
    ctx.update(overrides)
    return ctx


def _greedy(obs: np.ndarray, k: int) -> int:
    """Discrete(9) action that drives towards food ``k`` (PD on position and velocity)."""
    want = 3.0 * obs[4 + 3 * k : 6 + 3 * k] - obs[2:4]
    axis = np.where(want > 0.02, 2, np.where(want < -0.02, 1, 0))  # 0 stay, 1 minus, 2 plus
    return int(axis[0] * 3 + axis[1])


def _rollout(ctx, actions, **kwargs):
    """Observations ``[T + 1, n, obs_dim]`` and team rewards ``[T]`` under fixed actions."""
    env = cmarl_envs.make("dispersion", permute_agents=False, **kwargs)
    obs, _ = env.reset(seed=0, options={"context": ctx})
    trace, rewards = [np.stack([obs[a] for a in env.possible_agents])], []
    for a in actions:
        obs, rew, *_ = env.step({name: a[i] for i, name in enumerate(env.possible_agents)})
        trace.append(np.stack([obs[n] for n in env.possible_agents]))
        rewards.append(rew["agent_0"])
        if not env.agents:
            break
    return np.stack(trace), np.array(rewards)


@pytest.mark.parametrize("kwargs", [{}, {"action_mask_in_obs": True}, {"continuous_actions": True}])
def test_pettingzoo_parallel_api(kwargs):
    parallel_api_test(cmarl_envs.make("dispersion", **kwargs), num_cycles=200)


def test_pettingzoo_seed():
    parallel_seed_test(lambda: cmarl_envs.make("dispersion"), num_cycles=200)


def test_observation_layout_at_reset():
    env = cmarl_envs.make("dispersion")
    obs, _ = env.reset(seed=1, options={"context": FOOD})
    assert env.observation_space("agent_0").shape == (16,)
    for a in env.possible_agents:
        o = obs[a]
        np.testing.assert_array_equal(o[:4], 0.0)  # every agent at rest at the origin
        np.testing.assert_allclose(o[4::3], FOOD["food_x"], atol=1e-6)
        np.testing.assert_allclose(o[5::3], FOOD["food_y"], atol=1e-6)
        np.testing.assert_array_equal(o[6::3], 0.0)


def test_greedy_agents_eat_every_food_once_and_terminate():
    env = cmarl_envs.make("dispersion", max_cycles=100)
    obs, _ = env.reset(seed=0, options={"context": _pinned()})
    total, eaten_at = 0.0, {}
    for t in range(100):
        # Agent name i drives to food i: with every agent at the origin, the permutation is moot.
        obs, rew, term, trunc, infos = env.step({a: _greedy(obs[a], i) for i, a in enumerate(env.agents)})
        r = rew["agent_0"]
        assert len(set(rew.values())) == 1
        assert sum(infos[a]["individual_reward"] for a in env.possible_agents) == pytest.approx(r)
        flags = obs["agent_0"][6::3]
        for k in np.flatnonzero(flags):
            eaten_at.setdefault(int(k), t)
        assert r == sum(1 for k, s in eaten_at.items() if s == t), "+1 exactly at the step a food is eaten"
        if r:  # every agent sees the same flags
            assert all(np.array_equal(obs[a][6::3], flags) for a in env.possible_agents)
        total += r
        if term["agent_0"]:
            break
    assert term["agent_0"] and not trunc["agent_0"] and not env.agents
    assert total == 4.0 and sorted(eaten_at) == [0, 1, 2, 3]
    episode = episode_stats(infos["agent_0"])
    assert episode["return"] == 4.0 and episode["success"] and episode["food_eaten"] == 4
    assert episode["length"] == t + 1 < 100


def test_food_is_eaten_within_agent_plus_food_radius():
    eat = AGENT_RADIUS + 0.02
    # Food 0 just inside the eating distance of the origin, the others far away.
    ctx = _pinned(food_x=[eat - 1e-3, 0.9, -0.9, 0.9], food_y=[0.0, 0.9, 0.9, -0.9])
    obs, rew = _rollout(ctx, [[0] * 4])
    assert rew[0] == 1.0 and obs[1, 0, 6] == 1.0 and not obs[1, 0, 9::3].any()
    ctx = _pinned(food_x=[eat + 1e-3, 0.9, -0.9, 0.9], food_y=[0.0, 0.9, 0.9, -0.9])
    obs, rew = _rollout(ctx, [[0] * 4] * 3)
    assert not rew.any() and not obs[:, :, 6].any()


def test_simultaneous_arrivals_split_the_individual_reward():
    ctx = _pinned(food_x=[0.3, 0.9, -0.9, 0.9], food_y=[0.0, 0.9, 0.9, -0.9])
    env = cmarl_envs.make("dispersion", permute_agents=False)
    env.reset(seed=0, options={"context": ctx})
    for _ in range(30):  # agents 0 and 1 drive +x side by side, 2 and 3 stay
        _, rew, _, _, infos = env.step({"agent_0": 6, "agent_1": 6, "agent_2": 0, "agent_3": 0})
        if rew["agent_0"]:
            break
    assert rew["agent_0"] == 1.0
    assert [infos[a]["individual_reward"] for a in env.possible_agents] == [0.5, 0.5, 0.0, 0.0]


def test_eaten_food_pays_nothing_more():
    ctx = _pinned(food_x=[0.2, 0.9, -0.9, 0.9], food_y=[0.0, 0.9, 0.9, -0.9])
    # Agent 0 drives through food 0 and back over it again.
    actions = [[6, 0, 0, 0]] * 10 + [[3, 0, 0, 0]] * 20
    obs, rew = _rollout(ctx, actions, max_cycles=len(actions))
    assert rew.sum() == 1.0 and obs[-1, 0, 6] == 1.0
    crossings = np.abs(obs[1:, 0, 4]) < AGENT_RADIUS + 0.02  # food 0 - own position, x
    assert crossings.sum() > 1, "the agent is on the food at more than one step"


def test_positions_are_clamped_to_the_world():
    env = cmarl_envs.make("dispersion", continuous_actions=True, max_cycles=100)
    obs, _ = env.reset(seed=0, options={"context": _pinned(agent_force_scale=[1.6] * 4, agent_mass=0.4)})
    pushes = [np.array(p, np.float32) for p in ([1, 1], [-1, 1], [-1, -1], [1, -0.3])]
    for _ in range(100):
        obs, *_ = env.step({a: pushes[i] for i, a in enumerate(env.agents)})
        pos = np.stack([obs[a][:2] for a in env.possible_agents])
        assert (np.abs(pos) <= 1.0).all()
    np.testing.assert_allclose(np.abs(pos[:3]), 1.0)  # the corners
    assert pos[3, 0] == pytest.approx(1.0) and pos[3, 1] == pytest.approx(-1.0)


@pytest.mark.parametrize(
    "change",
    [
        {"agent_mass": 2.0},
        {"drag": 0.35},
        {"agent_force_scale": [1.0, 0.5, 1.0, 1.0]},
    ],
)
def test_physical_features_change_the_trajectory(change):
    actions = [[6, 2, 4, 8]] * 8
    base, _ = _rollout(_pinned(), actions)
    other, _ = _rollout(_pinned(**change), actions)
    np.testing.assert_array_equal(base[0], other[0])
    assert np.abs(base[-1, :, :4] - other[-1, :, :4]).max() > 1e-3


@pytest.mark.parametrize("feature", ["food_x", "food_y"])
def test_food_positions_change_the_reward(feature):
    near = _pinned(food_x=[0.3, -0.9, -0.9, 0.9], food_y=[0.3, 0.9, -0.9, -0.9])
    far = {**near, feature: [0.6 if k == 0 else v for k, v in enumerate(near[feature])]}
    actions = [[8, 0, 0, 0]] * 30  # agent 0 drives diagonally up-right
    _, rew_near = _rollout(near, actions, max_cycles=30)
    _, rew_far = _rollout(far, actions, max_cycles=30)
    assert rew_near.sum() == 1.0 and rew_far.sum() == 0.0


def test_matches_vmas_dispersion_rewards_and_observations():
    vmas = pytest.importorskip("vmas")
    torch = pytest.importorskip("torch")
    kwargs = {"n_agents": 4, "n_food": 4, "share_reward": True, "food_radius": 0.02}
    world = vmas.make_env("dispersion", num_envs=1, device="cpu", continuous_actions=True, seed=1, **kwargs)
    vobs = world.reset()
    food = np.stack([lm.state.pos[0].numpy() for lm in world.world.landmarks]).astype(np.float64)
    env = cmarl_envs.make("dispersion", continuous_actions=True, permute_agents=False)
    obs, _ = env.reset(seed=0, options={"context": _pinned(food_x=food[:, 0].tolist(), food_y=food[:, 1].tolist())})
    total = 0.0
    for _ in range(100):
        ours = np.stack([obs[a] for a in env.possible_agents])
        np.testing.assert_allclose(ours, np.stack([o[0].numpy() for o in vobs]), atol=1e-5)
        # Agent i heads for food i (a clipped P controller), so food gets eaten along the way.
        offsets = np.stack([ours[i, 4 + 3 * i : 6 + 3 * i] for i in range(4)])  # food i - own position
        actions = np.clip(5.0 * offsets, -1, 1).astype(np.float32)
        vobs, vrew, vdone, _ = world.step([torch.tensor(actions[i : i + 1]) for i in range(4)])
        obs, rew, term, *_ = env.step({a: actions[i] for i, a in enumerate(env.possible_agents)})
        assert rew["agent_0"] == vrew[0].item() and term["agent_0"] == bool(vdone[0])
        total += rew["agent_0"]
        if term["agent_0"]:
            break
    assert total == 4.0


class _WholeBatchEating(DispersionTask):
    """Eating as computed before issue 27's speed-up: an einsum over the ``[B, n, F, 2]`` gaps and
    every reduction over the whole batch."""

    def _eat(self) -> None:
        gap = self.world.pos[:, : self.n_agents, None] - self.food[:, None]
        on = np.einsum("bnfk,bnfk->bnf", gap, gap) < self.eat_distance**2
        fresh = on & ~self.eaten[:, None]
        on_count = fresh.sum(axis=1)
        just_eaten = on_count > 0
        self._reward = just_eaten.sum(axis=1).astype(np.float64)
        share = np.divide(1.0, on_count, out=np.zeros(on_count.shape), where=just_eaten)
        self._individual = (fresh * share[:, None]).sum(axis=2)
        self.eaten |= just_eaten


def test_eating_on_the_hit_rows_equals_the_whole_batch_bit_for_bit():
    """Rewards, individual shares, eaten flags and observations equal the whole-batch computation,
    with food shared by several agents (pinned at the start) and food eaten along random walks."""
    B, steps = 96, 160
    crowded = _pinned(food_x=[0.0, 0.03, -0.04, 0.5], food_y=[0.0, 0.02, 0.0, -0.3])  # 4 agents on 3 foods
    runs = []
    for task_class in (DispersionTask, _WholeBatchEating):
        env = BatchedJointVectorEnv(task_class, num_envs=B, max_cycles=40)
        rng = np.random.default_rng(3)
        out = [env.reset(seed=5)]
        for t in range(steps):
            if t % 50 == 10:
                mask = np.arange(B) % 3 == 0
                out.append(env.reset(options={"reset_mask": mask, "context": crowded}))
            out.append(env.step(random_actions(env, rng)))
        runs.append(out)
    assert first_difference(runs[1], runs[0]) is None
    steps_out = [o for o in runs[0] if len(o) == 5]
    rewards = np.stack([o[1] for o in steps_out])
    shares = np.stack([o[4]["individual_reward"] for o in steps_out])
    assert rewards.sum() > 3 * (B // 3) * 3, "the crowded starts and the random walks must both eat"
    assert ((shares > 0) & (shares < 1)).any(), "some food must be shared between agents"
