"""The nine SMACv2 unit types, one frozen dataclass each, with StarCraft II (LotV) values.

Values are Liquipedia's LotV figures at "Faster" speed, per real second, as collected in
``docs/skirmish.md``. SC2's data files count in game seconds ("Normal" speed); "Faster" runs
:data:`FASTER` = 1.4 game seconds per real second, 22.4 game loops per real second, so a
game-data rate is multiplied by 1.4 and a game-data delay divided by it. Time runs in
ticks of one game loop (1/22.4 s), 8 ticks per env step (SMACv2's ``step_mul``: 0.357 s).
The agents' units are the copies in SMACv2's map (``32x32_flat.SC2Map``, ``UnitData.xml``,
the ``*_RL`` units), which differ from the standard units the enemy fields in the
hydralisk's health and the medivac's speed (:attr:`UnitType.agent_hp`,
:attr:`UnitType.agent_speed`). The simulator reads these records once into lookup arrays
indexed by :attr:`UnitType.index`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

RACES: tuple[str, ...] = ("terran", "protoss", "zerg")


@dataclass(frozen=True)
class UnitType:
    """One unit type.

    :param name: lower-case unit name.
    :param race: ``"terran"``, ``"protoss"`` or ``"zerg"``.
    :param slot: 0-2, the unit's type bit within its race (SMACv2's ``unit_type_bits``).
    :param hp: hit points.
    :param shield: shield points (Protoss), absorbed before hit points.
    :param armor: armor, subtracted from each hit that reaches hit points.
    :param damage: damage per hit (heal per second for the medivac).
    :param hits: hits per attack (zealot and colossus hit twice).
    :param bonus: extra damage per hit against targets with ``bonus_vs``.
    :param bonus_vs: ``"armored"``, ``"light"`` or ``""``.
    :param cooldown: seconds between attacks.
    :param attack_range: edge-to-edge attack range (0.1 for melee).
    :param sight: sight range (centre distance).
    :param speed: distance per second.
    :param radius: collision radius.
    :param light: has the light attribute.
    :param armored: has the armored attribute.
    :param air: flies (no collisions; only units that hit air may attack it).
    :param hits_air: can attack air units.
    :param heals: heals allies instead of attacking (medivac).
    :param splash: ``"line"`` (colossus), ``"radius"`` (baneling) or ``""``.
    :param splash_size: line half-width or splash radius.
    :param suicide: dies in its attack (baneling).
    :param cooldown_norm: SMACv2's cooldown normaliser for the state (energy/200 for the medivac).
    :param regen: hit points regenerated per second while alive (Zerg).
    :param agent_hp: hit points of the agents' copy of the unit, where SMACv2's map changes them.
    :param agent_speed: speed of the agents' copy of the unit, where SMACv2's map changes it.
    """

    name: str
    race: str
    slot: int
    hp: float
    shield: float
    armor: float
    damage: float
    hits: int
    bonus: float
    bonus_vs: str
    cooldown: float
    attack_range: float
    sight: float
    speed: float
    radius: float
    light: bool = False
    armored: bool = False
    air: bool = False
    hits_air: bool = False
    heals: bool = False
    splash: str = ""
    splash_size: float = 0.0
    suicide: bool = False
    cooldown_norm: float = 1.0
    regen: float = 0.0
    agent_hp: float | None = None
    agent_speed: float | None = None

    @property
    def index(self) -> int:
        """Global type index, 0-8: ``3 * race + slot``."""
        return 3 * RACES.index(self.race) + self.slot

    @property
    def hp_of_agents(self) -> float:
        """Hit points of the agents' copy (team 0)."""
        return self.hp if self.agent_hp is None else self.agent_hp

    @property
    def speed_of_agents(self) -> float:
        """Speed of the agents' copy (team 0)."""
        return self.speed if self.agent_speed is None else self.agent_speed

    @property
    def shoot_range(self) -> float:
        """SMACv2's masked attack range: centre distance ``max(attack_range, 2)``."""
        return max(self.attack_range, 2.0)


#: game seconds per real second at SC2's "Faster" speed (SMACv2 runs at it: 22.4 game loops a second).
FASTER = 1.4
#: hit points per real second that every Zerg unit regenerates (``LifeRegenRate`` 0.2734 per game second).
ZERG_REGEN = 0.2734 * FASTER

MARINE = UnitType("marine", "terran", 0, 45, 0, 0, 6, 1, 0, "", 0.61, 5, 9, 3.15, 0.375,
                  light=True, hits_air=True, cooldown_norm=15)  # fmt: skip
MARAUDER = UnitType("marauder", "terran", 1, 125, 0, 1, 10, 1, 10, "armored", 1.07, 6, 10, 3.15, 0.5625,
                    armored=True, cooldown_norm=25)  # fmt: skip
# the agents' Medivac_RL: Speed 2.75 game units per game second (the standard medivac's 2.5: 3.5 /s)
MEDIVAC = UnitType("medivac", "terran", 2, 150, 0, 1, 12.6, 1, 0, "", 0.0, 4, 11, 3.5, 0.75,
                   armored=True, air=True, heals=True, cooldown_norm=200,
                   agent_speed=2.75 * FASTER)  # fmt: skip
STALKER = UnitType("stalker", "protoss", 0, 80, 80, 1, 13, 1, 5, "armored", 1.34, 6, 10, 4.13, 0.625,
                   armored=True, hits_air=True, cooldown_norm=35)  # fmt: skip
ZEALOT = UnitType("zealot", "protoss", 1, 100, 50, 1, 8, 2, 0, "", 0.86, 0.1, 9, 3.15, 0.5,
                  light=True, cooldown_norm=22)  # fmt: skip
COLOSSUS = UnitType("colossus", "protoss", 2, 200, 150, 1, 10, 2, 5, "light", 1.07, 7, 10, 3.15, 1.0,
                    armored=True, splash="line", splash_size=1.4, cooldown_norm=24)  # fmt: skip
ZERGLING = UnitType("zergling", "zerg", 0, 35, 0, 0, 5, 1, 0, "", 0.497, 0.1, 8, 4.13, 0.375,
                    light=True, cooldown_norm=11, regen=ZERG_REGEN)  # fmt: skip
# the agents' Hydralisk_RL: LifeMax 80 (the standard hydralisk's 90)
HYDRALISK = UnitType("hydralisk", "zerg", 1, 90, 0, 0, 12, 1, 0, "", 0.59, 5, 9, 3.15, 0.625,
                     light=True, hits_air=True, cooldown_norm=10, regen=ZERG_REGEN,
                     agent_hp=80)  # fmt: skip
BANELING = UnitType("baneling", "zerg", 2, 30, 0, 0, 18, 1, 17, "light", 0.0, 0.25, 8, 3.5, 0.375,
                    splash="radius", splash_size=2.2, suicide=True, cooldown_norm=1,
                    regen=ZERG_REGEN)  # fmt: skip

#: every type, by global index.
UNIT_TYPES: tuple[UnitType, ...] = (MARINE, MARAUDER, MEDIVAC, STALKER, ZEALOT, COLOSSUS, ZERGLING, HYDRALISK, BANELING)
assert all(u.index == i for i, u in enumerate(UNIT_TYPES))

#: the types a team of one race may not consist of only (SMACv2's exception types).
EXCEPTION_TYPES: frozenset[int] = frozenset({MEDIVAC.index, BANELING.index})

MEDIVAC_ENERGY_START = 50.0
MEDIVAC_ENERGY_MAX = 200.0
MEDIVAC_ENERGY_REGEN = 0.5625 * FASTER  # energy per second (EnergyRegenRate 0.5625 per game second)
HEAL_PER_ENERGY = 3.0  # hit points healed per energy
SHIELD_REGEN = 2.0 * FASTER  # shield points per second (2 per game second) ...
SHIELD_REGEN_DELAY = 10.0 / FASTER  # ... after this many seconds without damage (10 game seconds)
MIN_DAMAGE = 0.5  # per hit, after armor


def race_types(race: str) -> tuple[UnitType, UnitType, UnitType]:
    """The three types of ``race`` in slot order."""
    if race not in RACES:
        raise ValueError(f"race={race!r}: expected one of {RACES}")
    k = RACES.index(race)
    return UNIT_TYPES[3 * k], UNIT_TYPES[3 * k + 1], UNIT_TYPES[3 * k + 2]


def type_table(field: str) -> NDArray[np.float64]:
    """``[9]`` array of one numeric field or property over the types (booleans as 0/1)."""
    return np.array([float(getattr(u, field)) for u in UNIT_TYPES])
