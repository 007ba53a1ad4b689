"""dispersion_v0: see :mod:`cmarl_envs.physics.dispersion`."""

from cmarl_envs.core.base import module_api
from cmarl_envs.physics.dispersion import DispersionEnv, DispersionTask

task_class = DispersionTask
parallel_env, env, raw_env = module_api(DispersionEnv)

__all__ = ["env", "parallel_env", "raw_env", "task_class"]
