"""Passage: collisions with agents and the wall, the gap, the goals, and the context features."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import cmarl_envs
from cmarl_envs.physics._pymunk import LINE_MIN_DIST
from cmarl_envs.physics.passage import (
    AGENT_RADIUS,
    AGENT_SPACING,
    COLLISION_REWARD,
    N_SLOTS,
    PASSAGE_LENGTH,
    PASSAGE_WIDTH,
    SLOT_X,
    box_overlaps,
    gap_slots,
)

STAY = np.zeros(2, np.float32)
UP = np.array([0.0, 1.0], np.float32)
LEFT, RIGHT = np.array([-1.0, 0.0], np.float32), np.array([1.0, 0.0], np.float32)
IDENTITY = [0, 1, 2, 3, 4]


def _pinned(**overrides):
    ctx = {
        "gap_index": 9,
        "start_x": 0.0,
        "start_y": -0.55,
        "goal_x": 0.0,
        "goal_y": 0.55,
        "formation_angle": 0.0,
        "drag": 0.25,
        "agent_force_scale": [1.0] * 5,
        "agent_to_entity": IDENTITY,  # agent name i controls entity (formation slot) i
    }
    ctx.update(overrides)
    return ctx


def _run(ctx, policy, steps, **kwargs):
    """Step a continuous-action passage with ``policy(i, obs_i)``; return the per-step records."""
    env = cmarl_envs.make("passage", continuous_actions=True, **kwargs)
    obs, _ = env.reset(seed=0, options={"context": ctx})
    records = [(obs, None, None, None)]
    for _ in range(steps):
        obs, rew, term, _, infos = env.step({a: policy(i, obs[a]) for i, a in enumerate(env.possible_agents)})
        records.append((obs, rew["agent_0"], [infos[a]["individual_reward"] for a in env.possible_agents], term))
        if not env.agents:
            break
    return env, records


def _positions(records):
    return np.stack([np.stack([o[f"agent_{i}"][:2] for i in range(5)]) for o, *_ in records])  # [T + 1, 5, 2]


def _to_goal(i, obs):
    """A PD controller on the observed goal offset and velocity."""
    return np.clip(4.0 * obs[4:6] - 2.0 * obs[2:4], -1.0, 1.0).astype(np.float32)


@pytest.mark.parametrize("kwargs", [{}, {"action_mask_in_obs": True}, {"continuous_actions": True}, {"n_passages": 3}])
def test_pettingzoo_parallel_api(kwargs):
    parallel_api_test(cmarl_envs.make("passage", max_cycles=100, **kwargs), num_cycles=200)


def test_pettingzoo_seed():
    parallel_seed_test(lambda: cmarl_envs.make("passage"), num_cycles=200)


def test_observation_layout_and_plus_formation():
    env = cmarl_envs.make("passage", n_passages=2)
    obs, _ = env.reset(seed=0, options={"context": _pinned(start_x=0.2, goal_x=-0.1, gap_index=18)})
    assert env.observation_space("agent_0").shape == (10,)
    plus = AGENT_SPACING * np.array([[1, 0], [0, 1], [-1, 0], [0, -1], [0, 0]])
    gaps = SLOT_X[gap_slots(18, 2)]
    assert list(gap_slots(18, 2)) == [18, 8]
    for i, a in enumerate(env.possible_agents):
        o = obs[a]
        np.testing.assert_allclose(o[:2], np.array([0.2, -0.55]) + plus[i], atol=1e-6)
        np.testing.assert_array_equal(o[2:4], 0.0)
        np.testing.assert_allclose(o[:2] + o[4:6], np.array([-0.1, 0.55]) + plus[i], atol=1e-6)
        np.testing.assert_allclose(o[6::2] + o[0], gaps, atol=1e-6)
        np.testing.assert_allclose(o[7::2] + o[1], 0.0, atol=1e-6)


def test_the_wall_has_a_box_in_every_slot_but_the_gaps():
    env = cmarl_envs.make("passage", n_passages=4)
    env.reset(seed=0, options={"context": _pinned(gap_index=2)})
    boxes = sorted(round(s.bb.center().x, 4) for s in env.task.world.static_shapes(0))
    expected = sorted(round(float(x), 4) for k, x in enumerate(SLOT_X) if k not in (2, 7, 12, 17))
    assert boxes == expected and len(boxes) == N_SLOTS - 4
    env = cmarl_envs.make("passage", n_passages=N_SLOTS)
    env.reset(seed=0)
    assert not env.task.world.static_shapes(0), "20 gaps: no wall at all"


def test_agents_driven_into_each_other_pay_the_collision_penalty():
    # Entity 0 (right arm) drives left into entity 4 (centre), which drives right.
    def policy(i, obs):
        return LEFT if i == 0 else RIGHT if i == 4 else STAY

    _, records = _run(_pinned(), policy, 8)
    team = np.array([r for _, r, _, _ in records[1:]])
    ind = np.array([ind for _, _, ind, _ in records[1:]])  # [T, 5]
    pos = _positions(records)
    touching = np.linalg.norm(pos[1:, 0] - pos[1:, 4], axis=1) < 2 * AGENT_RADIUS
    assert touching[-4:].all() and not touching[0]
    # The penalty: -10 in both individual rewards, -10 once in the team reward.
    shaping = ind - COLLISION_REWARD * np.where(touching[:, None], [1, 0, 0, 0, 1], 0)
    assert np.abs(shaping[touching]).max() < 1.0, "once in contact the agents barely move"
    assert (ind[touching][:, [0, 4]] < -9.0).all()
    np.testing.assert_allclose(ind[:, 1:4], 0.0, atol=1e-9)
    np.testing.assert_allclose(team, shaping.sum(axis=1) + COLLISION_REWARD * touching, atol=1e-9)
    np.testing.assert_allclose(team[touching], ind[touching].sum(axis=1) - COLLISION_REWARD, atol=1e-9)


def test_an_agent_driving_into_the_wall_pays_the_wall_penalty():
    # Entity 1 (top arm) drives straight up at slot 9's x while the gap is at slot 3.
    _, records = _run(_pinned(start_x=float(SLOT_X[9]), gap_index=3), lambda i, o: UP if i == 1 else STAY, 40)
    pos = _positions(records)
    ind = np.array([ind for _, _, ind, _ in records[1:]])
    team = np.array([r for _, r, _, _ in records[1:]])
    assert pos[:, 1, 1].max() < -0.1, "the wall stops the agent"
    hit = ind[:, 1] < -5.0
    assert hit[-10:].all() and not hit[:5].any()
    np.testing.assert_allclose(team[hit], ind[hit].sum(axis=1), atol=1e-9)  # wall hits count once either way
    np.testing.assert_allclose(ind[:, [0, 2, 3, 4]], 0.0, atol=1e-9)


def test_an_agent_passes_through_the_gap():
    _, records = _run(_pinned(start_x=float(SLOT_X[9]), gap_index=9), lambda i, o: UP if i == 1 else STAY, 40)
    pos = _positions(records)
    ind = np.array([ind for _, _, ind, _ in records[1:]])
    assert pos[-1, 1, 1] > 0.1 + AGENT_RADIUS, "the agent is through, above the wall"
    assert (ind[:, 1] > -5.0).all(), "and it never touched the wall"
    assert abs(pos[-1, 1, 0] - SLOT_X[9]) < 1e-9


def test_agents_reaching_their_goals_terminate_the_episode():
    # No wall (20 gaps): the rigid formation translates to its goal and stops there.
    ctx = _pinned(start_x=-0.3, goal_x=0.4, formation_angle=0.3)
    env, records = _run(ctx, _to_goal, 500, n_passages=N_SLOTS)
    _, _, _, term = records[-1]
    assert all(term.values()) and len(records) - 1 < 150
    final = records[-1][0]
    assert all(np.linalg.norm(final[a][4:6]) <= AGENT_RADIUS / 2 for a in env.possible_agents)
    episode = env.metrics()
    assert episode["success"] and episode["agents_on_goal"] == 5 and episode["collisions"] == 0
    # The shaping terms telescope: the return is 100 x the summed start-goal distances.
    assert episode["return"] == pytest.approx(100 * 5 * np.hypot(0.7, 1.1), abs=100 * 5 * AGENT_RADIUS / 2)


def test_permute_agents_changes_which_name_owns_entity_0():
    env = cmarl_envs.make("passage")
    ctx = _pinned()
    del ctx["agent_to_entity"]
    owners = set()
    for seed in range(12):
        obs, _ = env.reset(seed=seed, options={"context": ctx})
        slot0 = np.array([AGENT_SPACING, -0.55])
        (owner,) = [a for a in env.possible_agents if np.allclose(obs[a][:2], slot0, atol=1e-6)]
        assert env.context["agent_to_entity"][env.possible_agents.index(owner)] == 0
        np.testing.assert_allclose(obs[owner][:2] + obs[owner][4:6], [AGENT_SPACING, 0.55], atol=1e-6)
        owners.add(owner)
    assert len(owners) > 2
    fixed = cmarl_envs.make("passage", permute_agents=False)
    for seed in range(3):
        obs, _ = fixed.reset(seed=seed, options={"context": ctx})
        np.testing.assert_allclose(obs["agent_0"][:2], [AGENT_SPACING, -0.55], atol=1e-6)


@pytest.mark.parametrize(
    "change",
    [
        {"start_x": 0.3},
        {"start_y": -0.4},
        {"formation_angle": 0.5},
        {"drag": 0.35},
        {"agent_force_scale": [1.0, 1.0, 1.0, 1.0, 0.5]},
    ],
)
def test_physical_features_change_the_trajectory(change):
    def policy(i, obs):
        return np.array([0.3 * (i - 2), 1.0], np.float32)

    _, base = _run(_pinned(), policy, 10)
    _, other = _run(_pinned(**change), policy, 10)
    assert np.abs(_positions(base)[1:] - _positions(other)[1:]).max() > 1e-3


@pytest.mark.parametrize("change", [{"goal_x": 0.3}, {"goal_y": 0.7}])
def test_goal_features_change_the_reward(change):
    def right(i, obs):
        return RIGHT

    _, base = _run(_pinned(), right, 10)
    _, other = _run(_pinned(**change), right, 10)
    np.testing.assert_array_equal(_positions(base), _positions(other))  # the same motion, paid differently
    assert abs(sum(r for _, r, _, _ in base[1:]) - sum(r for _, r, _, _ in other[1:])) > 1.0


def test_gap_index_changes_the_dynamics():
    def up(i, obs):
        return UP if i == 1 else STAY

    ctx = _pinned(start_x=float(SLOT_X[12]))
    _, through = _run({**ctx, "gap_index": 12}, up, 40)
    _, blocked = _run({**ctx, "gap_index": 11}, up, 40)
    assert _positions(through)[-1, 1, 1] > 0.2 and _positions(blocked)[-1, 1, 1] < -0.1


def test_matches_vmas_passage_until_the_first_contact():
    vmas = pytest.importorskip("vmas")
    torch = pytest.importorskip("torch")
    world = vmas.make_env("passage", num_envs=1, device="cpu", continuous_actions=True, seed=3, shared_reward=True)
    vobs = world.reset()
    pos = np.stack([a.state.pos[0].numpy() for a in world.world.agents])
    goals = np.stack([a.goal.state.pos[0].numpy() for a in world.world.agents])
    plus = AGENT_SPACING * np.array([[1, 0], [0, 1], [-1, 0], [0, -1], [0, 0]])
    slots = [int(np.argmin(np.linalg.norm(plus - (p - pos.mean(0)), axis=1))) for p in pos]
    (gap_x,) = [lm.state.pos[0, 0].item() for lm in world.world.landmarks[5:] if not lm.collide]
    ctx = _pinned(
        gap_index=int(np.argmin(np.abs(SLOT_X - gap_x))),
        start_x=float(pos.mean(0)[0]),
        start_y=float(pos.mean(0)[1]),
        goal_x=float(goals.mean(0)[0]),
        goal_y=float(goals.mean(0)[1]),
        agent_to_entity=slots,  # VMAS's agent i sits in formation slot slots[i]
    )
    env = cmarl_envs.make("passage", continuous_actions=True)
    obs, _ = env.reset(seed=0, options={"context": ctx})
    rng = np.random.default_rng(0)
    compared = 0
    for _ in range(40):
        ours = np.stack([obs[a] for a in env.possible_agents])
        np.testing.assert_allclose(ours, np.stack([o[0].numpy() for o in vobs]), atol=1e-5)
        actions = (0.3 * rng.uniform(-1, 1, size=(5, 2))).astype(np.float32)
        vobs, vrew, _, _ = world.step([torch.tensor(actions[i : i + 1]) for i in range(5)])
        obs, rew, *_ = env.step({a: actions[i] for i, a in enumerate(env.possible_agents)})
        if vrew[0].item() < -5.0:  # a contact: VMAS's soft springs and pymunk's rigid contacts part ways
            break
        assert rew["agent_0"] == pytest.approx(vrew[0].item(), abs=1e-3)
        compared += 1
    assert compared >= 8


def test_box_overlap_is_vmas_is_overlapping():
    pytest.importorskip("vmas")
    torch = pytest.importorskip("torch")
    from vmas.simulator.core import _get_closest_point_box

    rng = np.random.default_rng(0)
    points = np.stack([rng.uniform(-0.3, 0.3, 5000), rng.uniform(-0.25, 0.25, 5000)], axis=1)
    ours = box_overlaps(points[None], AGENT_RADIUS)[0]  # [N, 20]
    sphere = torch.tensor(points)
    for k in (8, 9, 10):
        box = torch.tensor([[SLOT_X[k], 0.0]], dtype=torch.float64).expand(len(points), 2)
        closest = _get_closest_point_box(box, torch.zeros(len(points), 1), PASSAGE_WIDTH, PASSAGE_LENGTH, sphere)
        inside = torch.linalg.vector_norm(sphere - box, dim=-1) < torch.linalg.vector_norm(box - closest, dim=-1)
        near = torch.linalg.vector_norm(sphere - closest, dim=-1) < AGENT_RADIUS + LINE_MIN_DIST
        np.testing.assert_array_equal(ours[:, k], (inside | near).numpy())
        assert 0 < ours[:, k].sum() < len(points)
