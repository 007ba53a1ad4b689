"""Traffic-signal control on SUMO grids (libsumo in-process, TraCI for further envs).

Importing this package loads nothing from SUMO; :mod:`cmarl_envs.traffic.grid_v0` does.
"""
