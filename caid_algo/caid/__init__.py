"""CAID's modules (encoder, identity decoder, action regulator) and the ``CAID`` algorithm."""

from caid_algo.caid.caid import CAID
from caid_algo.caid.encoder import ContextualStateEncoder
from caid_algo.caid.identity import AgentIdentityDecoder
from caid_algo.caid.regulator import ActionRegulator

__all__ = ["CAID", "ActionRegulator", "AgentIdentityDecoder", "ContextualStateEncoder"]
