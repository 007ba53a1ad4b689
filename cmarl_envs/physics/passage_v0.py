"""passage_v0: see :mod:`cmarl_envs.physics.passage`."""

from cmarl_envs.core.base import module_api
from cmarl_envs.physics.passage import PassageEnv, PassageTask

task_class = PassageTask
parallel_env, env, raw_env = module_api(PassageEnv)

__all__ = ["env", "parallel_env", "raw_env", "task_class"]
