"""balance_v0: see :mod:`cmarl_envs.physics.balance`."""

from cmarl_envs.core.base import module_api
from cmarl_envs.physics.balance import BalanceEnv, BalanceTask

task_class = BalanceTask
parallel_env, env, raw_env = module_api(BalanceEnv)

__all__ = ["env", "parallel_env", "raw_env", "task_class"]
