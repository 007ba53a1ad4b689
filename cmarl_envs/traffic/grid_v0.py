"""traffic_grid_v0: see :mod:`cmarl_envs.traffic.grid`."""

from cmarl_envs.core.base import module_api
from cmarl_envs.traffic.grid import TrafficGridEnv, TrafficGridTask

task_class = TrafficGridTask
parallel_env, env, raw_env = module_api(TrafficGridEnv)

__all__ = ["env", "parallel_env", "raw_env", "task_class"]
