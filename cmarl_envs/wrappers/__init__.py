"""Wrappers over cmarl (and other PettingZoo) envs."""

from cmarl_envs.wrappers.joint import JointAgentEnv
from cmarl_envs.wrappers.masked_sampling import (
    MaskedSamplingJointEnv,
    MaskedSamplingParallelEnv,
    legal_action,
    legal_joint_action,
)

__all__ = ["JointAgentEnv", "MaskedSamplingJointEnv", "MaskedSamplingParallelEnv", "legal_action", "legal_joint_action"]
