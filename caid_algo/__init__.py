"""caid_algo: CAID and the value-decomposition baselines (QMIX, VDN, QPLEX), SB3-style.

The algorithms land with the algorithm issue; this package holds their place in the layout.
"""

__version__ = "0.1.0"
