"""cmarl_envs: contextual cooperative multi-agent environments (physics, traffic, skirmish).

>>> import cmarl_envs
>>> env = cmarl_envs.make("balance")          # a PettingZoo ParallelEnv
>>> import gymnasium
>>> joint = gymnasium.make("cmarl_envs/Balance-v0")   # the joint-agent Gymnasium view
"""

from cmarl_envs.core.registry import gym_id, is_available, list_envs, make, register_gymnasium_ids

__version__ = "0.1.0"
__all__ = ["gym_id", "is_available", "list_envs", "make", "__version__"]

register_gymnasium_ids()
