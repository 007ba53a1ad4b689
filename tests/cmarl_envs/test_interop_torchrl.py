"""Consumer: TorchRL's ``PettingZooWrapper`` (BenchMARL's path), one env per family (the ``interop`` extra)."""

from __future__ import annotations

import multiprocessing

import pytest

_start_method = multiprocessing.get_start_method(allow_none=True)
torchrl = pytest.importorskip("torchrl")
# importing torchrl sets the process-wide start method to "spawn"; the rest of the suite (AsyncVectorEnv over
# gymnasium.make thunks that rely on cmarl_envs being imported) expects the platform's default
multiprocessing.set_start_method(_start_method, force=True)

from torchrl.envs import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import cmarl_envs  # noqa: E402

CASES = {
    "balance": {},
    "balance-continuous": {"continuous_actions": True},
    "protoss_5_vs_5": {},
    "protoss_5_vs_5-mask-in-obs": {"action_mask_in_obs": True},
    "traffic_grid3x4": {"max_cycles": 6},
}
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")


@pytest.mark.parametrize("return_state", [False, True])
@pytest.mark.parametrize("case", CASES)
def test_pettingzoo_wrapper_specs_and_rollout(case, return_state):
    env = PettingZooWrapper(
        cmarl_envs.make(case.split("-")[0], **CASES[case]), use_mask=True, return_state=return_state, seed=0
    )
    check_env_specs(env, seed=0)
    td = env.rollout(8, break_when_any_done=False)  # random actions, honouring the action mask
    agents = td["agent"]
    assert td.batch_size == (8,)
    assert ("info", "cmarl_episode_return") in agents.keys(True, True)
    assert ("state" in td.keys()) == return_state
    if "continuous" not in case:
        mask = agents["action_mask"]  # [T, n, A]
        action = agents["action"]  # [T, n]
        assert mask.gather(-1, action.unsqueeze(-1)).all(), "TorchRL's random actions honour our masks"
    env.close()
