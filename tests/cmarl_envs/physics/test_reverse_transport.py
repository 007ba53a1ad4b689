"""reverse_transport: PettingZoo contract, scripted pushes, the goal rule, every context feature."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import cmarl_envs
from cmarl_envs.core.engine import episode_stats
from cmarl_envs.physics.reverse_transport import AGENT_RADIUS, GOAL_RADIUS, ReverseTransportEnv

N = 4
PKG = N  # the package is the body after the agents
# Agents spread inside the box, apart from each other and from the walls.
SPREAD = {"agent_offset_x": [-0.1, 0.1, -0.1, 0.1], "agent_offset_y": [-0.1, -0.1, 0.1, 0.1]}
BASE: dict[str, Any] = {
    "package_x": 0.0,
    "package_y": 0.0,
    "goal_x": 1.0,
    "goal_y": 1.0,
    "package_mass": 50.0,
    "drag": 0.25,
    "agent_force_scale": [1.0] * N,
    **SPREAD,
}


def make_env(**kwargs: Any) -> ReverseTransportEnv:
    return cmarl_envs.make("reverse_transport", continuous_actions=True, permute_agents=False, **kwargs)


def run(context: dict[str, Any], push: tuple[float, float], steps: int) -> dict[str, Any]:
    """Every agent pushes with the unit action ``push``; returns the trajectory."""
    env = make_env()
    obs, _ = env.reset(seed=0, options={"context": context})
    w = env.task.world
    start = w.pos[0, PKG].copy()
    rewards, observations, terminated = [], [obs["agent_0"]], False
    action = np.asarray(push, np.float32)
    for _ in range(steps):
        obs, rew, term, trunc, infos = env.step({a: action for a in env.agents})
        rewards.append(rew["agent_0"])
        observations.append(obs["agent_0"])
        if term["agent_0"] or trunc["agent_0"]:
            terminated = term["agent_0"]
            break
    return {
        "moved": w.pos[0, PKG] - start,
        "rewards": np.array(rewards),
        "obs": np.array(observations),
        "terminated": terminated,
        "infos": infos,
        "steps": env.num_steps,
    }


@pytest.mark.parametrize("kwargs", [{}, {"action_mask_in_obs": True}, {"continuous_actions": True}])
def test_parallel_api(kwargs: dict[str, Any]) -> None:
    parallel_api_test(cmarl_envs.make("reverse_transport", **kwargs), num_cycles=150)


def test_parallel_seed() -> None:
    parallel_seed_test(lambda: cmarl_envs.make("reverse_transport"), num_cycles=150)


def test_observation_layout() -> None:
    env = make_env()
    ctx = {**BASE, "package_x": 0.3, "package_y": -0.2, "goal_x": -0.5, "goal_y": 0.4}
    obs, _ = env.reset(seed=0, options={"context": ctx})
    assert env.observation_space("agent_0").shape == (10,)
    o = obs["agent_1"]  # entity 1 without permutation
    own = np.array([0.3 + 0.1, -0.2 - 0.1])
    np.testing.assert_allclose(o[0:2], own, atol=1e-6)
    np.testing.assert_allclose(o[2:6], 0.0, atol=1e-6)  # own and package velocity at rest
    np.testing.assert_allclose(o[6:8], np.array([0.3, -0.2]) - own, atol=1e-6)
    np.testing.assert_allclose(o[8:10], [0.8, -0.6], atol=1e-6)
    assert env.state().shape == (40,)


def test_scripted_push_reaches_goal_and_terminates() -> None:
    # Agents against the right wall push +x; the goal overlaps the box once the package
    # has moved about 0.1 to the right.
    ctx = {
        **BASE,
        "goal_x": 0.5,
        "goal_y": 0.0,
        "agent_offset_x": [0.25] * N,
        "agent_offset_y": [-0.2, -0.07, 0.07, 0.2],
    }
    out = run(ctx, (1.0, 0.0), 100)
    assert out["terminated"], "the package never reached the goal"
    assert out["steps"] < 100
    assert out["rewards"][-1] == 0.0  # the step that reaches the goal pays no shaping
    assert (out["rewards"][:-1] >= 0).all() and (out["rewards"][5:-1] > 0).all()  # closer at every push
    assert episode_stats(out["infos"]["agent_0"])["success"] is True
    # The shaping adds up to 100 x the distance covered until the step before the goal.
    last_distance = np.linalg.norm(out["obs"][-2][8:10])
    assert out["rewards"].sum() == pytest.approx(100 * (0.5 - last_distance), abs=1e-4)


@pytest.mark.parametrize("push", [(1.0, 0.0), (0.0, -1.0), (-1.0, 1.0)])
def test_package_moves_in_pushed_direction(push: tuple[float, float]) -> None:
    out = run(BASE, push, 40)
    moved, d = out["moved"], np.asarray(push) / np.linalg.norm(push)
    assert moved @ d > 0.02  # about 0.04 in 40 steps
    perpendicular = moved - (moved @ d) * d
    assert np.linalg.norm(perpendicular) < 0.1 * (moved @ d)


def test_package_still_when_agents_stay() -> None:
    out = run(BASE, (0.0, 0.0), 30)
    np.testing.assert_array_equal(out["moved"], 0.0)
    np.testing.assert_array_equal(out["rewards"], 0.0)


def test_agents_cannot_leave_the_box() -> None:
    out = run(BASE, (1.0, 1.0), 60)
    offsets = -out["obs"][:, 6:8]  # own position - package position, agent 0
    assert np.abs(offsets).max() <= 0.3 - AGENT_RADIUS + 1e-3


def test_heavier_package_moves_less() -> None:
    light = run({**BASE, "package_mass": 25.0}, (1.0, 0.0), 50)["moved"][0]
    heavy = run({**BASE, "package_mass": 90.0}, (1.0, 0.0), 50)["moved"][0]
    assert light > 2.5 * heavy > 0


@pytest.mark.parametrize(
    ("goal", "on_goal"),
    [
        ((0.0, 0.0), True),  # centre inside the box
        ((0.29, -0.29), True),  # inside, near a corner
        ((0.3 + GOAL_RADIUS, 0.0), True),  # goal disc just over the right wall
        ((0.3 + GOAL_RADIUS + 0.01, 0.0), False),
        ((0.36, 0.36), True),  # 0.085 from the corner
        ((0.38, 0.38), False),  # 0.113 from the corner, although |dx|, |dy| < 0.3 + 0.09
    ],
)
def test_goal_overlap_is_box_sphere(goal: tuple[float, float], on_goal: bool) -> None:
    out = run({**BASE, "goal_x": goal[0], "goal_y": goal[1]}, (0.0, 0.0), 1)
    assert out["terminated"] is on_goal
    assert out["rewards"][0] == 0.0


def test_reset_is_a_pure_function_of_the_seed() -> None:
    def episode(env: ReverseTransportEnv) -> np.ndarray:
        env.reset(seed=7)
        rng = np.random.default_rng(0)
        frames = []
        for _ in range(30):
            obs, *_ = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
            frames.append(np.stack(list(obs.values())))
        return np.array(frames)

    used = make_env()
    used.reset(seed=1)
    for _ in range(20):  # leave contacts behind in the old space
        used.step({a: np.array([1.0, 1.0], np.float32) for a in used.agents})
    np.testing.assert_array_equal(episode(used), episode(make_env()))


# Each feature with two values; the run must differ in the listed quantity.
FEATURE_CASES = [
    ("package_x", 0.0, 0.8, "obs"),
    ("package_y", 0.0, -0.8, "obs"),
    ("goal_x", 1.0, -1.0, "rewards"),
    ("goal_y", 1.0, -1.0, "rewards"),
    ("agent_offset_x", [-0.1, 0.1, -0.1, 0.1], [0.2, 0.2, 0.2, 0.2], "moved"),
    ("agent_offset_y", [-0.1, -0.1, 0.1, 0.1], [-0.2, -0.2, -0.2, -0.2], "moved"),
    ("package_mass", 35.0, 70.0, "moved"),
    ("drag", 0.2, 0.35, "moved"),
    ("agent_force_scale", [1.0] * N, [1.5] * N, "moved"),
]


@pytest.mark.parametrize(("name", "a", "b", "what"), FEATURE_CASES)
def test_each_feature_changes_the_episode(name: str, a: Any, b: Any, what: str) -> None:
    runs = [run({**BASE, name: v}, (1.0, 1.0), 30) for v in (a, b)]
    assert np.abs(runs[0][what] - runs[1][what]).max() > 1e-3
    assert {f.name for f in make_env().get_context_features()} == {c[0] for c in FEATURE_CASES}


def test_render_draws_the_goal() -> None:
    env = make_env(render_mode="rgb_array")
    env.reset(seed=0, options={"context": {**BASE, "goal_x": 0.8, "goal_y": -0.8}})
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    green = (frame[..., 1] > 180) & (frame[..., 0] < 120) & (frame[..., 2] < 140)
    assert green.any()


def test_native_vector_env() -> None:
    vec = gymnasium.make_vec("cmarl_envs/ReverseTransport-v0", num_envs=3)
    obs, _ = vec.reset(seed=0)
    assert obs["obs"].shape == (3, N, 10)
    for _ in range(5):
        obs, rew, term, trunc, _ = vec.step(vec.action_space.sample())
    assert np.isfinite(obs["obs"]).all() and rew.shape == (3,)
    vec.close()


def test_scripted_push_matches_vmas() -> None:
    vmas = pytest.importorskip("vmas")
    torch = pytest.importorskip("torch")
    ys = [-0.2, -0.07, 0.07, 0.2]
    world = vmas.make_env("reverse_transport", num_envs=1, device="cpu", continuous_actions=True, seed=0)
    world.reset()
    package = world.scenario.package
    package.set_pos(torch.zeros(1, 2), batch_index=None)
    package.goal.set_pos(torch.tensor([[0.5, 0.0]]), batch_index=None)
    for y, agent in zip(ys, world.agents):
        agent.set_pos(torch.tensor([[0.25, y]]), batch_index=None)
    package.global_shaping = 100 * torch.linalg.vector_norm(package.state.pos - package.goal.state.pos, dim=1)
    theirs = []
    for _ in range(100):
        _, rews, dones, _ = world.step([torch.tensor([[1.0, 0.0]])] * N)
        theirs.append(package.state.pos[0, 0].item())
        if dones[0]:
            break
    ctx = {**BASE, "goal_x": 0.5, "goal_y": 0.0, "agent_offset_x": [0.25] * N, "agent_offset_y": ys}
    out = run(ctx, (1.0, 0.0), 100)
    assert abs(out["steps"] - len(theirs)) <= 2  # both reach the goal after about 82 steps
    ours = out["obs"][1:, 0] + out["obs"][1:, 6]  # package x = own x + (package x - own x)
    n = min(len(ours), len(theirs))
    np.testing.assert_allclose(ours[:n], theirs[:n], atol=2e-3)
