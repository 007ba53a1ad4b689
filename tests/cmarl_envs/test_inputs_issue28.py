"""Issue 28 (env side): a selector's bad return value, numpy numbers for skirmish's clock."""

from __future__ import annotations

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
