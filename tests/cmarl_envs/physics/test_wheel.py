"""wheel: PettingZoo contract, the speed reward, scripted spins, the pivot, every context feature."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import cmarl_envs
from cmarl_envs.core.engine import episode_stats
from cmarl_envs.physics._pymunk import COLLISION_SLOP
from cmarl_envs.physics.wheel import AGENT_RADIUS, WheelEnv

N = 4
LINE = N  # the line is the body after the agents
# Agents just clear of a horizontal line of length 1, two on each half, on opposite sides.
NEAR = {"agent_x": [0.4, -0.4, 0.2, -0.2], "agent_y": [0.04, -0.04, 0.04, -0.04]}
FAR = {"agent_x": [1.0, -1.0, 1.0, -1.0], "agent_y": [1.0, 1.0, -1.0, -1.0]}
BASE: dict[str, Any] = {
    "line_length": 1.0,
    "line_mass": 30.0,
    "desired_velocity": 0.05,
    "line_angle": 0.0,
    "drag": 0.25,
    "agent_force_scale": [1.0] * N,
    **NEAR,
}


def make_env(**kwargs: Any) -> WheelEnv:
    return cmarl_envs.make("wheel", continuous_actions=True, permute_agents=False, **kwargs)


def tangential(pos: np.ndarray, sign: float) -> np.ndarray:
    """``[n, 2]`` unit pushes around the origin: counter-clockwise for ``sign = 1``."""
    t = sign * np.stack([-pos[:, 1], pos[:, 0]], axis=1)
    return (t / np.linalg.norm(t, axis=1, keepdims=True)).astype(np.float32)


def spin(context: dict[str, Any], sign: float, steps: int) -> dict[str, Any]:
    """Every agent pushes tangentially around the pivot; returns the trajectory."""
    env = make_env()
    env.reset(seed=0, options={"context": context})
    w = env.task.world
    omega, angle, centre, rewards, observations = [], [], [], [], []
    for _ in range(steps):
        push = tangential(w.pos[0, :N], sign)
        obs, rew, *_ = env.step({a: push[i] for i, a in enumerate(env.agents)})
        omega.append(w.angvel[0, LINE])
        angle.append(w.angle[0, LINE])
        centre.append(w.pos[0, LINE].copy())
        rewards.append(rew["agent_0"])
        observations.append(obs["agent_0"])
    return {
        "omega": np.array(omega),
        "angle": np.array(angle),
        "centre": np.array(centre),
        "rewards": np.array(rewards),
        "obs": np.array(observations),
    }


@pytest.mark.parametrize("kwargs", [{}, {"action_mask_in_obs": True}, {"continuous_actions": True}])
def test_parallel_api(kwargs: dict[str, Any]) -> None:
    parallel_api_test(cmarl_envs.make("wheel", **kwargs), num_cycles=150)


def test_parallel_seed() -> None:
    parallel_seed_test(lambda: cmarl_envs.make("wheel"), num_cycles=150)


@pytest.mark.parametrize("angle", [np.pi / 3, -np.pi / 3])
def test_observation_layout(angle: float) -> None:
    env = make_env()
    obs, _ = env.reset(seed=0, options={"context": {**BASE, **FAR, "line_length": 1.2, "line_angle": angle}})
    assert env.observation_space("agent_0").shape == (13,)
    o, own = obs["agent_2"], np.array([1.0, -1.0])
    end = 0.6 * np.array([np.cos(angle), np.sin(angle)])
    np.testing.assert_allclose(o[0:2], own, atol=1e-6)
    np.testing.assert_allclose(o[2:4], 0.0, atol=1e-6)
    np.testing.assert_allclose(o[4:6], -own, atol=1e-6)
    np.testing.assert_allclose(o[6:8], end - own, atol=1e-6)
    np.testing.assert_allclose(o[8:10], -end - own, atol=1e-6)
    np.testing.assert_allclose(o[10:13], [np.mod(angle, np.pi), 0.0, 0.05], atol=1e-6)
    assert env.state().shape == (52,)


def test_reward_peaks_at_desired_speed() -> None:
    env = make_env()
    desired, drag = 0.08, 0.25
    speeds = np.array([-0.2, -0.12, -0.08, -0.05, 0.0, 0.03, 0.07, 0.08, 0.09, 0.15])
    rewards = []
    for target in speeds:
        env.reset(seed=0, options={"context": {**BASE, **FAR, "desired_velocity": desired, "drag": drag}})
        w = env.task.world
        w.angvel[0, LINE] = target / (1 - drag)  # the step's drag brings it to `target`
        obs, rew, *_ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
        assert w.angvel[0, LINE] == pytest.approx(target, abs=1e-12)
        assert obs["agent_0"][11] == pytest.approx(abs(target), abs=1e-6)
        rewards.append(rew["agent_0"])
    rewards = np.array(rewards)
    np.testing.assert_allclose(rewards, -np.abs(np.abs(speeds) - desired), atol=1e-12)
    assert rewards.max() == pytest.approx(0.0, abs=1e-12)
    assert set(speeds[rewards > -1e-9]) == {-0.08, 0.08}  # the peak is at |omega| = desired, either way
    assert (rewards <= 0).all()
    order = np.argsort(np.abs(np.abs(speeds) - desired))
    assert (np.diff(rewards[order]) <= 1e-12).all()  # falls off with the speed error, either side


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_tangential_pushes_spin_the_line(sign: float) -> None:
    # Agents on the side of the line that a push in direction `sign` meets.
    out = spin({**BASE, "agent_y": [-sign * y for y in NEAR["agent_y"]]}, sign, 40)
    assert (sign * out["omega"][5:] > 0.05).all()  # about 0.1 rad/s once in contact
    assert sign * out["angle"][-1] > 0.2
    assert (sign * np.diff(out["angle"]) >= 0).all()


def test_line_stays_pinned_under_random_play() -> None:
    # Agents start on the line and shove it at random: the pivot holds it at the origin to
    # within pymunk's contact tolerance (COLLISION_SLOP, 1 mm).
    env = cmarl_envs.make("wheel")
    env.reset(seed=3, options={"context": {"agent_x": [0.1, -0.2, 0.3, 0.0], "agent_y": [0.0, 0.0, 0.01, 0.2]}})
    w, rng = env.task.world, np.random.default_rng(0)
    worst = 0.0
    for _ in range(100):
        env.step({a: int(rng.integers(9)) for a in env.agents})
        worst = max(worst, float(np.abs(w.pos[0, LINE]).max()))
    assert worst < COLLISION_SLOP


def test_line_stays_pinned_under_a_steady_push() -> None:
    # All four agents press on one half of the line. pymunk's contact correction nudges the
    # line and the pivot pulls it back: it stays within a tenth of an agent radius, and
    # returns to the origin once the push stops.
    env = make_env()
    env.reset(seed=0, options={"context": {**BASE, "agent_x": [0.25] * N, "agent_y": [0.1] * N}})
    w, worst = env.task.world, 0.0
    for _ in range(40):
        push = tangential(w.pos[0, :N], -1.0)
        env.step({a: push[i] for i, a in enumerate(env.agents)})
        worst = max(worst, float(np.linalg.norm(w.pos[0, LINE])))
    assert worst < AGENT_RADIUS / 10
    for _ in range(20):
        env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert np.linalg.norm(w.pos[0, LINE]) < 1e-6


def test_agents_on_the_line_are_pushed_off() -> None:
    env = make_env()
    env.reset(
        seed=0, options={"context": {**BASE, "agent_x": [0.3, -0.25, 0.1, -0.4], "agent_y": [0.0, 0.01, -0.02, 0.0]}}
    )
    for _ in range(10):
        env.step({a: np.zeros(2, np.float32) for a in env.agents})
    w = env.task.world
    theta = w.angle[0, LINE]
    normal = np.array([-np.sin(theta), np.cos(theta)])
    clearance = np.abs(w.pos[0, :N] @ normal)  # distance of each agent centre from the line
    assert (clearance > AGENT_RADIUS).all()


def test_never_terminates() -> None:
    env = cmarl_envs.make("wheel")
    env.reset(seed=0)
    for step in range(1, 101):
        _, _, term, trunc, infos = env.step({a: 4 for a in env.agents})
        assert not any(term.values())
        assert all(trunc.values()) is (step == 100)
    assert set(episode_stats(infos["agent_0"])) >= {"return", "length", "mean_speed_error"}


# Each feature with two values; the run must differ in the listed quantity.
FEATURE_CASES = [
    ("line_length", 0.9, 1.4, "omega"),
    ("line_mass", 20.0, 40.0, "omega"),
    ("desired_velocity", 0.03, 0.07, "rewards"),
    ("line_angle", 0.0, 0.7, "omega"),
    ("agent_x", [0.4, -0.4, 0.2, -0.2], [0.45, -0.45, 0.3, -0.3], "omega"),
    ("agent_y", [0.04, -0.04, 0.04, -0.04], [0.2, -0.2, 0.04, -0.04], "omega"),
    ("drag", 0.2, 0.35, "omega"),
    ("agent_force_scale", [1.0] * N, [1.5] * N, "omega"),
]


@pytest.mark.parametrize(("name", "a", "b", "what"), FEATURE_CASES)
def test_each_feature_changes_the_episode(name: str, a: Any, b: Any, what: str) -> None:
    runs = [spin({**BASE, name: v}, -1.0, 30) for v in (a, b)]
    assert np.abs(runs[0][what] - runs[1][what]).max() > 1e-3
    assert {f.name for f in make_env().get_context_features()} == {c[0] for c in FEATURE_CASES}


def test_desired_velocity_changes_only_the_reward() -> None:
    slow, fast = (spin({**BASE, "desired_velocity": v}, 1.0, 20) for v in (0.03, 0.07))
    np.testing.assert_array_equal(slow["omega"], fast["omega"])
    assert not np.allclose(slow["rewards"], fast["rewards"])


def test_angle_bands_split_orientations() -> None:
    feature = {f.name: f for f in make_env().get_context_features()}["line_angle"]
    np.testing.assert_allclose(feature.train, (-np.pi / 4, np.pi / 4))
    np.testing.assert_allclose(feature.test, ((-np.pi / 2, -np.pi / 4), (np.pi / 4, np.pi / 2)))
    env = cmarl_envs.make("wheel", context_distribution="test")
    for seed in range(20):  # test lines are nearer vertical than horizontal, mod pi
        env.reset(seed=seed)
        theta = np.mod(env.context["line_angle"], np.pi)
        assert np.pi / 4 < theta < 3 * np.pi / 4


def test_render() -> None:
    env = make_env(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    red = (frame[..., 0] > 180) & (frame[..., 1] < 100) & (frame[..., 2] < 100)
    assert red.any()  # the pivot marker


def test_native_vector_env() -> None:
    vec = gymnasium.make_vec("cmarl_envs/Wheel-v0", num_envs=3)
    obs, _ = vec.reset(seed=0)
    assert obs["obs"].shape == (3, N, 13)
    for _ in range(5):
        obs, rew, term, trunc, _ = vec.step(vec.action_space.sample())
    assert np.isfinite(obs["obs"]).all() and (rew <= 0).all() and not term.any()
    vec.close()


def test_scripted_spin_matches_vmas() -> None:
    vmas = pytest.importorskip("vmas")
    torch = pytest.importorskip("torch")
    steps = 60
    world = vmas.make_env("wheel", num_envs=1, device="cpu", continuous_actions=True, seed=0, line_length=1.0)
    world.reset()
    line = world.scenario.line
    line.set_rot(torch.zeros(1, 1), batch_index=None)
    for agent, x, y in zip(world.agents, NEAR["agent_x"], NEAR["agent_y"]):
        agent.set_pos(torch.tensor([[x, y]]), batch_index=None)
    theirs = []
    for _ in range(steps):
        push = tangential(np.stack([a.state.pos[0].numpy() for a in world.agents]), -1.0)
        world.step([torch.tensor(push[i : i + 1]) for i in range(N)])
        theirs.append(line.state.rot.item())
    ours = spin(BASE, -1.0, steps)["angle"]
    # VMAS's spring contacts bounce (its omega wobbles by about 10%) and take up the first
    # push a little faster than rigid contacts; the angle turned agrees to a few percent.
    np.testing.assert_allclose(ours[19:], theirs[19:], rtol=0.04)
