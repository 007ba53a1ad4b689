"""The physics engine against the reference engine (one space per env, rebuilt at every reset).

:class:`~cmarl_envs.physics._pymunk.PhysicsBatch` reuses each env's space across episodes and
steps every space from one loop of direct C calls; the reference
(:mod:`cmarl_envs.physics._pymunk_reference`) is the engine before issue 27. On the same seeds
and actions every observation, reward, termination, truncation and info must be equal bit
for bit, over several episodes with autoresets and a partial reset with a pinned context.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pymunk
import pytest
from envtools import PHYSICS_TASKS
from test_sharded_vector import first_difference, random_actions

import cmarl_envs  # noqa: F401  (registers the ids)
from cmarl_envs.core.registry import gym_id
from cmarl_envs.physics._pymunk import PhysicsBatch
from cmarl_envs.physics._pymunk_reference import ReferencePhysicsBatch
from cmarl_envs.physics._task import PhysicsTask

#: short episodes, so that every run covers several autoresets (the tasks also end early).
MAX_CYCLES = {"balance": 30, "dispersion": 30, "passage": 30, "reverse_transport": 25, "wheel": 30}
STEPS = {1: 120, 7: 100, 64: 70}


def make(task: str, B: int, engine: type, monkeypatch: pytest.MonkeyPatch, **kwargs) -> gymnasium.vector.VectorEnv:
    with monkeypatch.context() as m:
        m.setattr(PhysicsTask, "physics_engine", engine)
        env = gymnasium.make_vec(gym_id(task), num_envs=B, max_cycles=MAX_CYCLES[task], **kwargs)
    assert type(env.unwrapped.task.world) is engine
    return env


def run(env: gymnasium.vector.VectorEnv, steps: int, seed: int, dtype=None) -> list:
    """Reset with ``seed``; ``steps`` random steps, and halfway a reset of the odd envs with a pinned drag."""
    rng = np.random.default_rng(seed)
    out = [env.reset(seed=seed)]
    for t in range(steps):
        if t == steps // 2:
            mask = np.arange(env.num_envs) % 2 == 1
            out.append(env.reset(seed=[100 + b for b in range(env.num_envs)], options={"reset_mask": mask}))
        out.append(env.step(random_actions(env, rng, dtype)))
    return out


@pytest.mark.parametrize("B", sorted(STEPS))
@pytest.mark.parametrize("task", PHYSICS_TASKS)
def test_engine_equals_the_reference_bit_for_bit(task, B, monkeypatch):
    ours = run(make(task, B, PhysicsBatch, monkeypatch), STEPS[B], seed=B)
    theirs = run(make(task, B, ReferencePhysicsBatch, monkeypatch), STEPS[B], seed=B)
    assert first_difference(theirs, ours) is None
    ended = sum(int(out[2].sum() + out[3].sum()) for out in ours[1:] if len(out) == 5)
    assert ended >= B, "the run must cover autoresets"


@pytest.mark.parametrize("task", ["balance", "reverse_transport"])
def test_continuous_actions_equal_the_reference(task, monkeypatch):
    kwargs = {"continuous_actions": True}
    ours = run(make(task, 5, PhysicsBatch, monkeypatch, **kwargs), 60, seed=4, dtype=np.float64)
    theirs = run(make(task, 5, ReferencePhysicsBatch, monkeypatch, **kwargs), 60, seed=4, dtype=np.float64)
    assert first_difference(theirs, ours) is None


@pytest.mark.parametrize("task", PHYSICS_TASKS)
def test_an_episode_after_resets_equals_it_in_a_fresh_engine(task, monkeypatch):
    # Episodes that end in contact (balance's package on its line, wheel's agents on the
    # line) are where a cached impulse would leak into the next episode.
    used = make(task, 4, PhysicsBatch, monkeypatch)
    run(used, 70, seed=1)
    fresh = make(task, 4, PhysicsBatch, monkeypatch)
    after = run_from(used, seed=9)
    assert first_difference(run_from(fresh, seed=9), after) is None


def run_from(env: gymnasium.vector.VectorEnv, seed: int, steps: int = 40) -> list:
    rng = np.random.default_rng(seed)
    out = [env.reset(seed=seed)]
    out += [env.step(random_actions(env, rng)) for _ in range(steps)]
    return out


def test_envs_never_interact_however_far_a_body_flies():
    # Env 1's agent 0 is thrown at 400 m/s from the spot where every env's line turns (each
    # env's world lies at the origin of its own space): env 0 and env 2 run exactly as without it.
    from cmarl_envs.physics.wheel import WheelTask

    def trace(throw: bool) -> np.ndarray:
        task = WheelTask(3)
        task.reset_envs(np.arange(3), [{f.name: f.default_value() for f in task.features}] * 3)
        states = []
        for t in range(60):
            if throw and t == 5:
                agent = task.world.bodies[1][0]
                agent.position, agent.velocity = (0.0, 0.0), (400.0, 3.0)
                task.world._read_all()  # the arrays the next step starts from
            task.step(np.full((3, task.n_agents), 8))
            states.append(task.world._state.copy())
        return np.stack(states)

    calm, thrown = trace(False), trace(True)
    np.testing.assert_array_equal(calm[:, [0, 2]], thrown[:, [0, 2]])
    assert np.abs(thrown[:, 1, 0, 1]).max() > 50, "the thrown agent did fly far"
    assert not np.array_equal(calm[:, 1], thrown[:, 1])
    world = WheelTask(3).world
    for space in world.spaces:  # what has shapes holds one env's bodies only
        owners = {b for b, bodies in enumerate(world.bodies) if any(body.space is space for body in bodies)}
        assert len(owners) == 1


def test_shapeless_worlds_share_one_space_without_any_shape():
    from cmarl_envs.physics.dispersion import DispersionTask

    world = DispersionTask(40).world
    assert world.shared and len(world.spaces) == 1
    assert not world.spaces[0].shapes and not world.spaces[0].constraints, "nothing there can touch"


def test_builders_the_engine_cannot_reset_are_refused():
    def slide(space: pymunk.Space, static: pymunk.Body) -> list[pymunk.Body]:
        body = pymunk.Body(1.0, 1.0)
        space.add(body, pymunk.Circle(body, 0.1), pymunk.SlideJoint(static, body, (0, 0), (0, 0), 0.0, 1.0))
        return [body]

    with pytest.raises(NotImplementedError, match="PivotJoint"):
        PhysicsBatch(2, slide)
    with pytest.raises(ValueError, match="num_envs=0"):
        PhysicsBatch(0, slide)
    with pytest.raises(ValueError, match="substeps=0"):
        PhysicsBatch(1, slide, substeps=0)
    sizes = iter([1, 1, 2])

    def uneven(space: pymunk.Space, static: pymunk.Body) -> list[pymunk.Body]:
        bodies = [pymunk.Body(1.0, 1.0) for _ in range(next(sizes))]
        space.add(*bodies)
        return bodies

    with pytest.raises(RuntimeError, match="returned 2 bodies"):
        PhysicsBatch(2, uneven)


@pytest.mark.parametrize("task", PHYSICS_TASKS)
def test_a_pickled_env_runs_the_same_episodes(task):
    # SB3's and SuperSuit's subprocess vector envs pickle the env; the engine's C handles are
    # rebound on unpickling, and the next reset restores the space as built.
    import pickle

    env = cmarl_envs.make(task, max_cycles=20)
    rng = np.random.default_rng(0)
    env.reset(seed=1)
    for _ in range(7):
        env.step({a: int(rng.integers(9)) for a in env.agents})
    copy = pickle.loads(pickle.dumps(env))
    traces = []
    for e in (env, copy):
        obs, _ = e.reset(seed=5)
        trace, actions = [obs], np.random.default_rng(2).integers(0, 9, size=(30, 5))
        for a in actions:
            if not e.agents:
                obs, _ = e.reset()
            trace.append(e.step({n: int(a[i]) for i, n in enumerate(e.agents)})[0])
        traces.append(trace)
    assert first_difference(*traces) is None
