"""Mixing networks, all ``(agent_qs [B, T, n], state [B, T, d]) -> [B, T, 1]``."""

from caid_algo.mixers.qmix import QMixer
from caid_algo.mixers.qplex import QPLEXMixer
from caid_algo.mixers.vdn import VDNMixer

__all__ = ["QMixer", "QPLEXMixer", "VDNMixer"]
