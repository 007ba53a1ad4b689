"""Traffic-signal control on SUMO (libsumo in-process, TraCI for further envs).

Generated grids (``traffic_grid3x4``, ``traffic_grid4x4``: :mod:`cmarl_envs.traffic.grid_v0`),
any network and route file (``traffic_net``: :mod:`cmarl_envs.traffic.net_v0`), and
reference controllers (:mod:`cmarl_envs.traffic.baselines`). Importing this package loads
nothing from SUMO; the env modules do.
"""
