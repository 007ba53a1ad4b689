"""One-battle builders shared by the skirmish mechanics and SMACv2-fidelity tests."""

from __future__ import annotations

import numpy as np

from cmarl_envs.skirmish.sim import Battle


def battle(types, pos, n_allies=1):
    """Battle 0 of a batch of one: ``types`` placed at ``pos``, the first ``n_allies`` on the agents' side."""
    types = np.asarray(types)
    bt = Battle.empty(1, n_allies, len(types) - n_allies)
    bt.place(0, types, np.asarray(pos, float))
    return bt


def orders(kind, target, direction=None):
    """One unit's ``(kind, direction, target)`` order arrays."""
    kind = np.asarray([kind])
    return kind, np.zeros_like(kind) if direction is None else np.asarray([direction]), np.asarray([target])
