"""reverse_transport_v0: see :mod:`cmarl_envs.physics.reverse_transport`."""

from cmarl_envs.core.base import module_api
from cmarl_envs.physics.reverse_transport import ReverseTransportEnv, ReverseTransportTask

task_class = ReverseTransportTask
parallel_env, env, raw_env = module_api(ReverseTransportEnv)

__all__ = ["env", "parallel_env", "raw_env", "task_class"]
