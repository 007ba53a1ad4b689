"""wheel_v0: see :mod:`cmarl_envs.physics.wheel`."""

from cmarl_envs.core.base import module_api
from cmarl_envs.physics.wheel import WheelEnv, WheelTask

task_class = WheelTask
parallel_env, env, raw_env = module_api(WheelEnv)

__all__ = ["env", "parallel_env", "raw_env", "task_class"]
