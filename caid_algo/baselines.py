"""The value-decomposition baselines: ``QMIX``, ``VDN`` and ``QPLEX``, on the shared base."""

from __future__ import annotations

from typing import ClassVar

from torch import nn

from caid_algo.common.off_policy import ValueDecomposition
from caid_algo.mixers import QMixer, QPLEXMixer, VDNMixer


class QMIX(ValueDecomposition):
    """QMIX (Rashid et al., ICML 2018, arxiv.org/abs/1803.11485) as PyMARL2 runs it.

    Shared GRU agent over (observation, last action, one-hot agent index), monotonic
    hypernetwork mixer over the state, TD(lambda) with double Q. Defaults: the CAID paper's
    Table 2 (:data:`caid_algo.common.defaults.TABLE2`). Parameters: see
    :class:`~caid_algo.common.off_policy.ValueDecomposition`.
    """

    mixer_class: ClassVar[type[nn.Module]] = QMixer


class VDN(ValueDecomposition):
    """VDN (Sunehag et al., AAMAS 2018, arxiv.org/abs/1706.05296): ``Q_tot = sum_i Q_i``.

    Same agent, learner and defaults as :class:`QMIX`; parameters: see
    :class:`~caid_algo.common.off_policy.ValueDecomposition`.
    """

    mixer_class: ClassVar[type[nn.Module]] = VDNMixer


class QPLEX(ValueDecomposition):
    """QPLEX (Wang et al., ICLR 2021, arxiv.org/abs/2008.01062): duplex dueling with attention over the joint action.

    Same agent, learner (double Q, TD(lambda)) and defaults as :class:`QMIX` (PyMARL2's
    ``qplex.yaml`` differs only in the mixer); the target uses the value part of the target
    mixer at the double-Q greedy actions, where the advantage part is zero. Parameters: see
    :class:`~caid_algo.common.off_policy.ValueDecomposition`.
    """

    mixer_class: ClassVar[type[nn.Module]] = QPLEXMixer
