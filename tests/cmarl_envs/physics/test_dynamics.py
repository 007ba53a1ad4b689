"""VMAS's integration rule: the same speed for the same force, the same control period.

Dispersion has no contacts, so its agents are pure VMAS point masses: velocity
``v_t = (1 - drag) v_{t-1} + (F / m) dt`` and position ``x_t = x_{t-1} + v_t dt``. When
VMAS is installed (the ``bench`` extra) the same actions are replayed in VMAS itself.
"""

from __future__ import annotations

import numpy as np
import pytest
from envtools import TASK_NAMES

import cmarl_envs

pytestmark = pytest.mark.skipif("dispersion" not in TASK_NAMES, reason="dispersion not available")
DT = 0.1


def _context(**overrides):
    env = cmarl_envs.make("dispersion")
    ctx = {f.name: f.default_value() for f in env.get_context_features()}
    ctx.update(overrides)
    return ctx


def _trajectory(actions, continuous=False, **ctx):
    env = cmarl_envs.make("dispersion", permute_agents=False, continuous_actions=continuous, max_cycles=len(actions))
    obs, _ = env.reset(seed=0, options={"context": _context(**ctx)})
    out = [np.stack([obs[a][:4] for a in env.possible_agents])]
    for a in actions:
        obs, *_ = env.step({name: a[i] for i, name in enumerate(env.possible_agents)})
        out.append(np.stack([obs[n][:4] for n in env.possible_agents]))
    return np.stack(out)  # [T + 1, n, (x, y, vx, vy)]


@pytest.mark.parametrize(("mass", "drag", "scale"), [(1.0, 0.25, 1.0), (2.0, 0.3, 1.3), (0.7, 0.2, 0.7)])
def test_point_mass_follows_vmas_integration(mass, drag, scale):
    steps = 8
    traj = _trajectory(
        [[6, 0, 0, 0]] * steps, agent_mass=mass, drag=drag, agent_force_scale=[scale, 1.0, 1.0, 1.0]
    )  # agent 0 pushes +x with force 1 N * scale
    v = x = 0.0
    for t in range(1, steps + 1):
        v = (1 - drag) * v + scale / mass * DT
        x = x + v * DT
        assert traj[t, 0, 2] == pytest.approx(v, rel=1e-5)
        assert traj[t, 0, 0] == pytest.approx(x, rel=1e-5)
    assert np.allclose(traj[:, 1:], 0.0), "agents that stay do not move"


def test_terminal_speed_is_vmas_s():
    # v* = (F / m) dt / drag = 0.4 F / m with VMAS's drag 0.25; start far from the clamp.
    traj = _trajectory([[6, 0, 0, 0]] * 60)
    assert traj[-1, 0, 0] == pytest.approx(1.0), "the world clamps x to [-1, 1]"
    traj = _trajectory([[np.array([0.5, 0.0], np.float32)] + [np.zeros(2, np.float32)] * 3] * 40, continuous=True)
    assert traj[-1, 0, 2] == pytest.approx(0.4 * 0.5, rel=1e-3)


def test_diagonal_and_five_action_modes():
    env = cmarl_envs.make("dispersion", permute_agents=False, n_discrete_actions=5)
    env.reset(seed=0, options={"context": _context()})
    obs, *_ = env.step({"agent_0": 4, "agent_1": 1, "agent_2": 0, "agent_3": 3})  # +y, -x, stay, -y
    v = {a: obs[a][2:4] for a in env.possible_agents}
    assert v["agent_0"][1] > 0 and v["agent_0"][0] == 0
    assert v["agent_1"][0] < 0 and v["agent_1"][1] == 0
    assert not v["agent_2"].any()
    assert v["agent_3"][1] < 0
    env9 = cmarl_envs.make("dispersion", permute_agents=False)
    env9.reset(seed=0, options={"context": _context()})
    obs, *_ = env9.step({"agent_0": 8, "agent_1": 4, "agent_2": 5, "agent_3": 7})  # ++, --, -+, +-
    signs = [np.sign(obs[a][2:4]).tolist() for a in env9.possible_agents]
    assert signs == [[1, 1], [-1, -1], [-1, 1], [1, -1]]


def test_matches_vmas_dispersion_step_for_step():
    vmas = pytest.importorskip("vmas")
    torch = pytest.importorskip("torch")
    steps = 30
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps, 4, 2)).astype(np.float32)
    world = vmas.make_env(
        "dispersion",
        num_envs=1,
        device="cpu",
        continuous_actions=True,
        seed=0,
        n_agents=4,
        n_food=4,
        share_reward=True,
        food_radius=0.02,
    )
    vobs = world.reset()
    theirs = [np.stack([o[0, :4].numpy() for o in vobs])]
    for a in actions:
        vobs, *_ = world.step([torch.tensor(a[i : i + 1]) for i in range(4)])
        theirs.append(np.stack([o[0, :4].numpy() for o in vobs]))
    ours = _trajectory(list(actions), continuous=True)
    np.testing.assert_allclose(ours, np.stack(theirs), atol=1e-5)


@pytest.mark.parametrize("name", [n for n in TASK_NAMES if n in ("balance", "passage", "reverse_transport", "wheel")])
def test_direct_pymunk_calls_match_the_public_api(name, monkeypatch):
    # The engine calls pymunk's C iterators directly; the reference engine can use pymunk's
    # public batch API instead: the two must agree bit for bit.
    from cmarl_envs.physics import _space_io
    from cmarl_envs.physics._pymunk_reference import ReferencePhysicsBatch
    from cmarl_envs.physics._task import PhysicsTask

    actions = np.random.default_rng(0).integers(0, 9, size=(40, 5))

    def run():
        env = cmarl_envs.make(name, max_cycles=40)
        obs, _ = env.reset(seed=3)
        trace = [np.stack(list(obs.values()))]
        for a in actions:
            obs, *_ = env.step({n: int(a[i]) for i, n in enumerate(env.agents)})
            trace.append(np.stack(list(obs.values())))
            if not env.agents:
                break
        return env.task.world, np.stack(trace)

    world, direct = run()
    monkeypatch.setattr(_space_io, "C", None)
    monkeypatch.setattr(PhysicsTask, "physics_engine", ReferencePhysicsBatch)
    reference, public = run()
    assert type(world).__name__ == "PhysicsBatch" and not reference._io[0].fast
    np.testing.assert_array_equal(direct, public)
