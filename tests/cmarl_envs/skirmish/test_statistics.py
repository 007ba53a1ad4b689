"""Skirmish's SMACv2 statistics: type frequencies, layouts, mirroring, policies, batching."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from envtools import legal_joint

import cmarl_envs
from cmarl_envs.core.engine import ContextualBatch, episode_stats
from cmarl_envs.core.registry import gym_id
from cmarl_envs.skirmish import scenarios
from cmarl_envs.skirmish.env import SkirmishTask
from cmarl_envs.skirmish.units import RACES

RESETS = 2000


@pytest.fixture(scope="module", params=["terran", "protoss", "zerg"])
def train_contexts(request):
    race = request.param
    sampler = ContextualBatch(SkirmishTask(1, scenario=f"{race}_5_vs_6")).samplers[0]
    rng = np.random.default_rng(0)
    return race, [sampler.next(rng)[0] for _ in range(RESETS)]


def test_type_frequencies_match_smacv2_within_003(train_contexts):
    race, contexts = train_contexts
    lo = 3 * RACES.index(race)
    types = np.concatenate([c["ally_type"] for c in contexts]) - lo
    freq = np.bincount(types, minlength=3) / len(types)
    np.testing.assert_allclose(freq, scenarios.TRAIN_TYPE_PROBS, atol=0.03)
    extra = np.array([c["enemy_type"][5] for c in contexts]) - lo  # the sixth enemy is drawn, not mirrored
    np.testing.assert_allclose(np.bincount(extra, minlength=3) / RESETS, scenarios.TRAIN_TYPE_PROBS, atol=0.03)
    layouts = np.array([c["layout"] for c in contexts])
    assert abs((layouts == scenarios.SURROUNDED).mean() - 0.5) < 0.03 and set(layouts) == {0, 1}


def test_enemies_mirror_the_allies_and_exception_teams_are_redrawn(train_contexts):
    race, contexts = train_contexts
    for c in contexts:
        assert c["enemy_type"][:5] == c["ally_type"]
        assert not set(c["ally_type"]) <= {2, 8}, "never a team of medivacs or banelings only"


def test_env_resets_draw_the_same_statistics():
    env = cmarl_envs.make("zerg_5_vs_5")
    types = []
    for s in range(400):
        env.reset(seed=s)
        types += env.context["ally_type"]
    freq = np.bincount(np.array(types) - 6, minlength=3) / len(types)
    np.testing.assert_allclose(freq, scenarios.TRAIN_TYPE_PROBS, atol=0.05)


def test_test_split_uses_other_races_and_layouts():
    sampler = ContextualBatch(SkirmishTask(1, scenario="protoss_10_vs_11"), context_distribution="test").samplers[0]
    rng = np.random.default_rng(1)
    contexts = [sampler.next(rng)[0] for _ in range(300)]
    types = np.concatenate([c["ally_type"] + c["enemy_type"] for c in contexts])
    assert set(types) == {0, 1, 2, 6, 7, 8}
    assert {c["layout"] for c in contexts} == {scenarios.CORNERS, scenarios.FLANKS}


def test_reflect_start_positions_mirror_across_the_map():
    env = cmarl_envs.make("terran_10_vs_11", permute_agents=False)
    for s in range(20):
        env.reset(seed=s, options={"context": {"layout": scenarios.REFLECT}})
        pos = env.task.battle.pos[0]
        allies, enemies = pos[:10], pos[10:]
        np.testing.assert_allclose(enemies[:10, 0], 32.0 - allies[:, 0])
        np.testing.assert_allclose(enemies[:10, 1], allies[:, 1])
        assert (allies[:, 0] <= 15).all() and (enemies[10:, 0] >= 16).all()
        assert env.context["enemy_type"][:10] == env.context["ally_type"]


def test_surrounded_start_puts_allies_in_the_centre_and_enemies_on_diagonals():
    ally, enemy = scenarios.start_positions(scenarios.SURROUNDED, 7, 5, 5)
    assert (np.abs(ally - 16) <= 1).all()
    off = enemy - 16
    assert (np.abs(np.abs(off[:, 0]) - np.abs(off[:, 1])) <= 1.0 + 1e-9).all(), "on the diagonals"


def _win_rate(policy: str, B: int = 32) -> float:
    task = SkirmishTask(B, scenario="protoss_5_vs_5")
    eng = ContextualBatch(task)
    eng.reset(np.arange(B), seeds=list(range(B)))
    rng = np.random.default_rng(0)
    won = np.zeros(B, bool)
    while not eng.done.all():
        before = eng.done.copy()
        if policy == "focus":
            actions = task.by_agent(task.heuristic_policy())
        else:
            actions = (rng.random((B, task.n_agents, task.n_actions)) * eng.action_masks()).argmax(-1)
        eng.step(actions)
        ended = eng.done & ~before
        won[ended] = task._won[ended]
    return float(won.mean())


def test_focus_fire_wins_clearly_more_often_than_random():
    focus, random = _win_rate("focus"), _win_rate("random")
    assert focus >= random + 0.3, (focus, random)


def test_batched_engine_matches_single_envs_over_long_rollouts():
    B, steps, seed, name = 4, 80, 21, "zerg_10_vs_11"
    vec = gymnasium.make_vec(gym_id(name), num_envs=B, max_cycles=30)
    singles = [gymnasium.make(gym_id(name), max_cycles=30) for _ in range(B)]
    vobs, _ = vec.reset(seed=seed)
    sobs = [e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]
    rng = np.random.default_rng(3)
    done = np.zeros(B, bool)
    for _ in range(steps):
        for i in range(B):
            for key in ("obs", "state", "action_mask"):
                np.testing.assert_array_equal(vobs[key][i], sobs[i][key])
        a = legal_joint(vobs["action_mask"], rng.integers(0, vec.single_action_space.nvec[0], (B, 10)))
        vobs, vrew, vterm, vtrunc, _ = vec.step(a)
        for i, e in enumerate(singles):
            if done[i]:
                sobs[i], _ = e.reset()
                continue
            sobs[i], r, te, tr, _ = e.step(a[i])
            assert vrew[i] == r and vterm[i] == te and vtrunc[i] == tr
        done = vterm | vtrunc


def test_episode_statistics_and_return_scale():
    env = cmarl_envs.make("protoss_5_vs_5", permute_agents=False)
    _, infos = env.reset(seed=2)
    total = 0.0
    while env.agents:
        actions = env.task.heuristic_policy()[0]
        _, rew, term, trunc, infos = env.step({a: int(actions[i]) for i, a in enumerate(env.agents)})
        total += rew["agent_0"]
    ep = episode_stats(infos["agent_0"])
    assert set(ep) >= {"battle_won", "allies_left", "enemies_left", "return", "length"}
    assert ep["return"] == pytest.approx(total) and 0 <= total <= 20.0 + 1e-9
    if ep["battle_won"]:
        assert ep["enemies_left"] == 0 and ep["allies_left"] > 0 and total > 10


def test_bad_arguments_are_clear_errors():
    with pytest.raises(ValueError, match="continuous_actions"):
        cmarl_envs.make("protoss_5_vs_5", continuous_actions=True)
    with pytest.raises(ValueError, match="scenario"):
        cmarl_envs.make("protoss_5_vs_5", scenario="protoss_3_vs_3")
    with pytest.raises(ValueError, match="difficulty"):
        cmarl_envs.make("protoss_5_vs_5", difficulty="insane")
    env = cmarl_envs.make("zerg_5_vs_5", race="terran", n_allies=3, n_enemies=4)
    assert env.n_agents == 3 and env.n_actions == 10 and env.metadata["name"] == "terran_3_vs_4_v0"
    env.reset(seed=0)
    assert all(t in (0, 1, 2) for t in env.context["ally_type"] + env.context["enemy_type"])


def test_joint_sampler_keeps_pinned_features_and_mirrors_pinned_allies():
    env = cmarl_envs.make("protoss_5_vs_6")
    allies = [5, 5, 4, 3, 3]
    for s in range(5):
        env.reset(seed=s, options={"context": {"ally_type": allies}})
        assert env.context["ally_type"] == allies and env.context["enemy_type"][:5] == allies
    explicit = cmarl_envs.make("protoss_5_vs_5", contexts={"colossi": {"ally_type": [5] * 5, "layout": 0}})
    explicit.reset(seed=0)
    assert explicit.context["layout"] == 0 and explicit.context["enemy_type"] == [5] * 5
