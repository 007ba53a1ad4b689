"""What every family shares: contexts, the batched task interface, the base env, the registry."""

from cmarl_envs.core.base import CMARLParallelEnv
from cmarl_envs.core.context import ContextFeature, ContextSampler, context_space
from cmarl_envs.core.engine import ContextualBatch
from cmarl_envs.core.task import BatchedTask
from cmarl_envs.core.vector import BatchedJointVectorEnv

__all__ = [
    "BatchedJointVectorEnv",
    "BatchedTask",
    "CMARLParallelEnv",
    "ContextFeature",
    "ContextSampler",
    "ContextualBatch",
    "context_space",
]
