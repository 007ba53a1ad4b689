"""Skirmish: a SMACv2-style Terran / Protoss / Zerg combat simulator (numpy state, numba-compiled step).

``units`` (the nine unit types), ``scenarios`` (the scenario table and generators),
``sim`` (the batched kernel), ``ai`` (the scripted enemy), ``env`` (the task and the
PettingZoo env), ``skirmish_v0`` (the versioned module); ``_kernel`` (the compiled hot
paths), ``sim_reference`` and ``env_reference`` (the numpy code they must match).
"""
