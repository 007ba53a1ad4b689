"""Skirmish: a SMACv2-style Terran / Protoss / Zerg combat simulator in numpy.

``units`` (the nine unit types), ``scenarios`` (the scenario table and generators),
``sim`` (the batched kernel), ``ai`` (the scripted enemy), ``env`` (the task and the
PettingZoo env), ``skirmish_v0`` (the versioned module).
"""
