"""User-facing errors for the usual mistakes in the env argument: a task name for a Gymnasium id, an AEC env."""

from __future__ import annotations

import gymnasium
import pytest

from caid_algo import CAID, QMIX
from cmarl_envs.physics import balance_v0


@pytest.mark.parametrize(
    ("given", "meant"),
    [
        ("balance", "cmarl_envs/Balance-v0"),
        ("Balance-v0", "cmarl_envs/Balance-v0"),
        ("cmarl_envs/balance-v0", "cmarl_envs/Balance-v0"),
        ("cmarl_envs/Balance-v9", "cmarl_envs/Balance-v0"),
        ("protoss_5v5", "cmarl_envs/Protoss5Vs5-v0"),
        ("reverse-transport", "cmarl_envs/ReverseTransport-v0"),
    ],
)
def test_a_task_name_suggests_its_gymnasium_id(given, meant):
    with pytest.raises(ValueError, match=f"did you mean '{meant}'") as info:
        CAID(given)
    assert isinstance(info.value.__cause__, gymnasium.error.Error), "Gymnasium's own error is kept as the cause"


def test_an_unrelated_unknown_id_keeps_gymnasiums_error():
    with pytest.raises(gymnasium.error.NameNotFound):
        QMIX("NoSuchTaskAnywhere-v0")


def test_an_aec_env_says_to_wrap_it_with_aec_to_parallel():
    with pytest.raises(ValueError, match=r"pettingzoo\.utils\.conversions\.aec_to_parallel"):
        CAID(balance_v0.env(), n_envs=1)


def test_a_factory_of_aec_envs_says_the_same():
    with pytest.raises(ValueError, match=r"AEC env .*aec_to_parallel"):
        QMIX(balance_v0.env, n_envs=2)
