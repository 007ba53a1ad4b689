"""Issue 28: sizes the machine cannot hold are refused with the estimate, before anything is built
(pymunk died with SIGSEGV, numpy raised a bare MemoryError). The machine is a fixed 8 GB here."""

from __future__ import annotations

import gymnasium as gym
import pytest

import cmarl_envs
from cmarl_envs.core import memory
from cmarl_envs.core.registry import make_vector

GB = 10**9
REAL_AVAILABLE = memory.available_bytes  # before the fixture patches it


@pytest.fixture(autouse=True)
def machine_of_8_gb(monkeypatch):
    monkeypatch.setattr(memory, "available_bytes", lambda: 8 * GB)
    monkeypatch.delenv(memory.SKIP_VARIABLE, raising=False)


CASES = [
    (
        lambda: gym.make_vec("cmarl_envs/Balance-v0", num_envs=10**7),
        r"num_envs=10000000 with n_agents=4 needs about 2\.8 TB of memory \(277\.8 kB per env\), "
        r"more than the 8\.0 GB available on this machine: expected at most about 28797 envs",
    ),
    (lambda: gym.make_vec("cmarl_envs/Balance-v0", num_envs=10**5), r"num_envs=100000 with n_agents=4 needs about 27"),
    (
        lambda: cmarl_envs.make("balance", n_agents=10**5),
        r"n_agents=100000 needs about 500\.2 GB of memory for one",
    ),
    (lambda: gym.make("cmarl_envs/Wheel-v0", n_agents=10**5), r"n_agents=100000 needs about"),
    (
        lambda: gym.make_vec("cmarl_envs/Protoss5Vs5-v0", num_envs=10**7),
        r"num_envs=10000000 with n_allies=5, n_enemies=5",
    ),
    (lambda: cmarl_envs.make("protoss_5_vs_5", n_allies=10**5), r"n_allies=100000, n_enemies=5 needs about"),
    (lambda: cmarl_envs.make("dispersion", n_food=10**8), r"n_agents=4, n_food=100000000 needs about"),
    (lambda: make_vector("passage", num_envs=10**7, num_workers=2), r"num_envs=10000000 with 5 agents of 8"),
]


@pytest.mark.parametrize(("build", "message"), CASES)
def test_a_size_the_machine_cannot_hold_is_refused_with_the_figure(build, message):
    with pytest.raises(ValueError, match=message) as err:
        build()
    assert "8.0 GB available" in str(err.value) and "CMARL_SKIP_MEMORY_CHECK=1" in str(err.value)


def test_one_env_too_big_says_that_none_fits():
    with pytest.raises(ValueError, match="expected smaller sizes: not one env of these sizes fits"):
        cmarl_envs.make("balance", n_agents=10**5)


def test_sizes_that_fit_are_built():
    vec = gym.make_vec("cmarl_envs/Balance-v0", num_envs=64)
    vec.reset(seed=0)
    assert vec.unwrapped.engine.bytes_per_env > 0 and vec.unwrapped.task.bytes_per_env > 0
    vec.close()
    assert cmarl_envs.make("protoss_10_vs_11").task.bytes_per_env < 100_000


def test_check_fits_is_skipped_where_the_memory_is_unknown_or_on_request(monkeypatch):
    assert memory.check_fits(10**7, 1e6, available=10**14) == 1e13
    monkeypatch.setattr(memory, "available_bytes", lambda: None)
    assert memory.check_fits(10**7, 1e6) == 1e13
    monkeypatch.setattr(memory, "available_bytes", lambda: 8 * GB)
    with pytest.raises(ValueError, match="10.0 TB"):
        memory.check_fits(10**7, 1e6)
    monkeypatch.setenv(memory.SKIP_VARIABLE, "1")
    assert memory.check_fits(10**7, 1e6) == 1e13


def test_the_machine_says_how_much_memory_it_has():
    free = REAL_AVAILABLE()
    assert free is None or free > 0
    assert memory.format_bytes(2.75e12) == "2.8 TB" and memory.format_bytes(512) == "512 B"


#: bytes per env measured on Linux (CPython 3.11, pymunk 7.4, numpy 2.4): the growth of the
#: process's resident memory over building, resetting and stepping 2,000 envs (20,000 skirmish)
MEASURED = {
    "balance": 305_000,
    "dispersion": 56_000,
    "passage": 259_000,
    "reverse_transport": 270_000,
    "wheel": 173_000,
    "protoss_5_vs_5": 26_500,
    "zerg_10_vs_11": 61_000,
}


@pytest.mark.parametrize("name", sorted(MEASURED))
def test_the_estimates_lean_low_but_close_to_what_was_measured(name):
    vec = make_vector(name, num_envs=2)
    estimate = max(vec.engine.bytes_per_env, vec.task.bytes_per_env)
    vec.close()
    assert 0.7 * MEASURED[name] <= estimate <= MEASURED[name], f"{name}: {estimate:.0f} bytes per env"
