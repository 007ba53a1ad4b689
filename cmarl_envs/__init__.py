"""cmarl_envs: contextual cooperative multi-agent environments (physics, traffic, skirmish).

>>> import cmarl_envs
>>> env = cmarl_envs.make("balance")          # a PettingZoo ParallelEnv
>>> import gymnasium
>>> joint = gymnasium.make("cmarl_envs/Balance-v0")   # the joint-agent Gymnasium view
"""

# Before anything imports numba: its compiled cache goes under the user's cache folder.
from cmarl_envs.core.cache import configure_numba_cache

configure_numba_cache()

from cmarl_envs.core.registry import gym_id, is_available, list_envs, make, register_gymnasium_ids  # noqa: E402

__version__ = "0.1.0"
__all__ = ["gym_id", "is_available", "list_envs", "make", "__version__"]

register_gymnasium_ids()
