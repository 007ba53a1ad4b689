"""Consumer: RLlib's ``ParallelPettingZooEnv`` and its env checker, one env per family.

Runs where ``ray[rllib]`` is installed. ``ray[rllib]`` 2.61 pins ``gymnasium==1.2.2``, older
than the rest of the suite's, so the shared dev venv leaves it out and these tests skip
there; in an env with RLlib, our package runs on the gymnasium RLlib brings.
``check_multiagent_environments`` is what RLlib runs when it builds an algorithm: it steps
unmasked random actions, so the envs are built with ``masked_actions="noop"``.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip(
    "ray.rllib", reason='ray.rllib does not import here: pip install "ray[rllib]" (it pins gymnasium 1.2.2)'
)

from ray.rllib.env.multi_agent_env import MultiAgentEnv  # noqa: E402
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv  # noqa: E402
from ray.rllib.utils.pre_checks.env import check_multiagent_environments  # noqa: E402

import cmarl_envs  # noqa: E402

FAMILIES = {"balance": 10, "protoss_5_vs_5": 10, "traffic_grid3x4": 4}  # max_cycles: short episodes
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")


def _wrap(name: str, **kwargs) -> ParallelPettingZooEnv:
    return ParallelPettingZooEnv(cmarl_envs.make(name, masked_actions="noop", max_cycles=FAMILIES[name], **kwargs))


@pytest.mark.parametrize("name", FAMILIES)
def test_check_multiagent_environments(name):
    env = _wrap(name)
    assert isinstance(env, MultiAgentEnv)
    check_multiagent_environments(env)
    env.close()


@pytest.mark.parametrize("name", FAMILIES)
def test_random_episode_through_the_wrapper(name):
    env = _wrap(name)
    obs, infos = env.reset(seed=0)
    for aid in env.possible_agents:
        env.get_action_space(aid).seed(0)
    steps, replaced = 0, 0
    while True:
        actions = {aid: env.get_action_space(aid).sample() for aid in obs}
        obs, rewards, terms, truncs, infos = env.step(actions)
        steps += 1
        assert set(rewards) <= set(env.possible_agents)
        assert all(np.isscalar(r) or np.ndim(r) == 0 for r in rewards.values())
        for aid, info in infos.items():  # numbers and arrays only: RLlib stacks them
            assert all(isinstance(v, (int, float, np.number, np.ndarray, bool, np.bool_)) for v in info.values()), aid
            replaced += int(info["masked_action_replaced"])
        if terms["__all__"] or truncs["__all__"]:
            break
    assert steps == FAMILIES[name] or terms["__all__"]
    assert np.isfinite(infos[next(iter(infos))]["cmarl_episode_return"])
    env.close()
