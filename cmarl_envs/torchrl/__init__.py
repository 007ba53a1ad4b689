"""Our tasks as native TorchRL envs, in the multi-agent layout of ``VmasEnv`` and BenchMARL (the ``interop`` extra).

``make_torchrl_env("balance", num_envs=1024)`` is one env of ``batch_size=[1024]`` whose step is
one call of our batched step; :mod:`cmarl_envs.torchrl.specs` lists its keys.
"""

from cmarl_envs.torchrl.env import NativeTorchRLEnv, make_torchrl_env
from cmarl_envs.torchrl.specs import CONTEXT, EPISODE, GROUP

__all__ = ["CONTEXT", "EPISODE", "GROUP", "NativeTorchRLEnv", "make_torchrl_env"]
