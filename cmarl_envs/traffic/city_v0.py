"""traffic_jinan_3x4, traffic_hangzhou_4x4, traffic_newyork_16x1, traffic_cityflow: :mod:`cmarl_envs.traffic.city`."""

from cmarl_envs.core.base import module_api
from cmarl_envs.traffic.city import TrafficCityEnv, TrafficCityTask

task_class = TrafficCityTask
parallel_env, env, raw_env = module_api(TrafficCityEnv)

__all__ = ["env", "parallel_env", "raw_env", "task_class"]
