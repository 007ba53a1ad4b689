"""skirmish_v0: see :mod:`cmarl_envs.skirmish.env`."""

from cmarl_envs.core.base import module_api
from cmarl_envs.skirmish.env import SkirmishEnv, SkirmishTask

task_class = SkirmishTask
parallel_env, env, raw_env = module_api(SkirmishEnv)

__all__ = ["env", "parallel_env", "raw_env", "task_class"]
