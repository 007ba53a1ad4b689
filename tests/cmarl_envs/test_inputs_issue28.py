"""Issue 28 (env side): a selector's bad return value, numpy numbers for skirmish's clock."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import cmarl_envs


@pytest.mark.parametrize("returned", [["heavy"], {"id": "heavy"}, np.array(["heavy"]), "nope", None])
def test_a_context_selector_returning_no_id_is_our_error(returned):
    env = cmarl_envs.make(
        "balance",
        contexts={"light": {"package_mass": 2.0}, "heavy": {"package_mass": 9.0}},
        context_selector=lambda *_: returned,
    )
    with pytest.raises(ValueError, match=r"context_selector returned .*: expected one of the ids \['light', 'heavy'\]"):
        env.reset(seed=0)


def test_a_context_selector_returning_an_id_still_works():
    env = cmarl_envs.make(
        "balance",
        contexts={"light": {"package_mass": 2.0}, "heavy": {"package_mass": 9.0}},
        context_selector=lambda *_: "heavy",
    )
    env.reset(seed=0)
    assert env.context_id == "heavy" and env.context["package_mass"] == 9.0


@pytest.mark.parametrize("seconds", [np.float32(0.5), np.float64(0.5), np.int64(1), 0.5])
def test_skirmish_step_seconds_takes_numpy_numbers(seconds):
    env = cmarl_envs.make("terran_5_vs_5", step_seconds=seconds)
    assert env.task.step_seconds == float(seconds) and type(env.task.step_seconds) is float


@pytest.mark.parametrize(
    ("seconds", "error"),
    [
        ("0.5", TypeError),
        (True, TypeError),
        (np.bool_(True), TypeError),
        (1 + 0j, TypeError),
        (0, ValueError),
        (-0.5, ValueError),
        (float("inf"), ValueError),
        (float("nan"), ValueError),
    ],
)
def test_skirmish_step_seconds_refuses_what_is_not_a_positive_number(seconds, error):
    with pytest.raises(error, match="step_seconds must be a positive finite number of seconds, got "):
        cmarl_envs.make("terran_5_vs_5", step_seconds=seconds)


def test_a_dead_skirmish_agent_observes_zeros_until_the_episode_ends():
    """SMAC's convention, kept and documented (the env's docstring and docs/skirmish.md)."""
    env = cmarl_envs.make("protoss_5_vs_5", permute_agents=False)
    _, infos = env.reset(seed=0)
    rng = np.random.default_rng(0)
    dead: set[str] = set()
    checked = 0
    while env.agents:
        actions = {a: int(rng.choice(np.flatnonzero(infos[a]["action_mask"]))) for a in env.agents}
        obs, rewards, _, _, infos = env.step(actions)
        if not env.agents:
            break
        for a in env.agents:
            if a in dead or env.task.battle.alive[0, int(a.split("_")[1])] == 0:
                dead.add(a)
                assert not obs[a].any(), f"{a} is dead: its observation is all zeros"
                assert infos[a]["action_mask"].tolist() == [1] + [0] * (env.n_actions - 1)
                assert rewards[a] == rewards["agent_0"]
                checked += 1
        assert env.agents == env.possible_agents, "the dead stay in the episode"
    assert dead and checked > len(dead), "the seed gives an episode in which an agent dies before the end"
    doc = (Path(__file__).parents[2] / "docs" / "skirmish.md").read_text()
    for text in (doc, type(env).__doc__):
        assert "observation is all" in " ".join(text.split()) and "zeros" in text and "until the episode ends" in text
