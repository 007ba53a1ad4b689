"""BenchMARL 1.5.2 on TorchRL 0.15: the two names it needs that TorchRL renamed or tightened.

BenchMARL 1.5.2 pins ``torchrl<0.12``; installed beside our TorchRL 0.15 (``--no-deps``) it
imports ``SyncDataCollector`` (renamed ``Collector``, same arguments) and builds its Q-value
modules with a spec that TorchRL 0.15's new action-shape check misreads (it takes the agents'
dimension for the action's own and refuses BenchMARL's correct ``[B, n]`` actions). Nothing is
changed where the names are already as BenchMARL expects.
"""

from __future__ import annotations

import importlib
import inspect
import sys
from typing import Any

#: BenchMARL's modules that build ``QValueModule`` (``from torchrl.modules import QValueModule``).
_Q_VALUE_USERS = ("benchmarl.algorithms.qmix", "benchmarl.algorithms.vdn", "benchmarl.algorithms.iql")


def patch_collectors() -> None:
    """Give ``torchrl.collectors`` the old name ``SyncDataCollector`` where only ``Collector`` exists;
    before BenchMARL is imported (it imports the name at import time)."""
    collectors = importlib.import_module("torchrl.collectors")
    if not hasattr(collectors, "SyncDataCollector"):
        collectors.SyncDataCollector = collectors.Collector


def patch_q_value_modules() -> None:
    """BenchMARL's Q-learners build their ``QValueModule`` without TorchRL 0.15's action-shape check."""
    from torchrl.modules import QValueModule

    if "strict_shape" not in inspect.signature(QValueModule.__init__).parameters:
        return  # a TorchRL without the check

    class BenchmarlQValueModule(QValueModule):
        """``QValueModule`` with ``strict_shape=False`` unless given (BenchMARL's actions are ``[B, n]``)."""

        def __init__(self, *args: Any, strict_shape: Any = False, **kwargs: Any) -> None:
            super().__init__(*args, strict_shape=strict_shape, **kwargs)

    for name in _Q_VALUE_USERS:
        module = sys.modules.get(name) or importlib.import_module(name)
        if getattr(module, "QValueModule", None) is QValueModule:
            module.QValueModule = BenchmarlQValueModule


def patch() -> None:
    """Make BenchMARL 1.5.2 run on the TorchRL installed here (both patches; a no-op where not needed)."""
    patch_collectors()
    patch_q_value_modules()
