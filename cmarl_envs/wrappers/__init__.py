"""Wrappers over cmarl (and other PettingZoo) envs."""

from cmarl_envs.wrappers.joint import JointAgentEnv

__all__ = ["JointAgentEnv"]
