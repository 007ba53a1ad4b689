"""caid_algo: CAID and the paper's baselines (QMIX, VDN, QPLEX, CW/OW-QMIX, COLA, VMIX, RIIT, ROMA, RODE), SB3-style.

>>> from caid_algo import CAID
>>> model = CAID("cmarl_envs/Balance-v0")  # doctest: +SKIP
>>> model.learn(1_000_000)  # doctest: +SKIP
"""

from caid_algo.actor_critic import RIIT, VMIX
from caid_algo.baselines import QMIX, QPLEX, VDN
from caid_algo.caid import CAID
from caid_algo.cola import COLA
from caid_algo.rode import RODE
from caid_algo.roma import ROMA
from caid_algo.version import __version__
from caid_algo.wqmix import CWQMIX, OWQMIX

__all__ = ["CAID", "COLA", "CWQMIX", "OWQMIX", "QMIX", "QPLEX", "RIIT", "RODE", "ROMA", "VDN", "VMIX", "__version__"]
