"""SMACv2's enemy spotting, the source of its observation quirk (``smacv2_observation_quirk=True``).

SMACv2 (``starcraft2.py``, ``get_obs_agent``) builds the agents' observations one agent at a
time, in an order it shuffles on every call, and keeps two marks per enemy: which agent
spotted it first (``enemy_tags``) and which agents it counts as spotted for
(``obs_enemies``). An agent that sees an unspotted enemy (centre distance below its sight
range, dead or alive) spots it for every agent (``prob_obs_enemy = 1``, the default). When
the agent being processed finds an enemy not spotted for it, it clears its whole enemy
block built so far: the features of every enemy with a lower index are lost, though the
agent may see them. After every step, the marks of dead enemies and of enemies whose
spotter died are cleared, so a dead enemy that no agent stands near wipes the features of
the enemies before it, every step.

With ``prob_obs_enemy = 1`` an enemy is spotted for every agent or for none, so the state
is one spotter per enemy, and the quirk reduces to: agent ``a`` loses the features of the
enemies before enemy ``e`` when ``e`` has no spotter at the start of the pass and ``a`` is
processed before the first live agent that sees ``e``. :func:`spot_enemies` computes it,
vectorised over battles, agents and enemies; the env runs a compiled copy
(``_kernel.spot_enemies``), checked against this one bit for bit. The processing order is
a pseudo-random function of the episode's ``layout_seed`` and step (:func:`order_keys`), so
episodes stay a pure function of their seed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cmarl_envs.skirmish.sim import SIGHT, Battle

_M = np.uint64(0x9E3779B97F4A7C15)
_T = np.uint64(0xD1B54A32D192ED03)
_A = np.uint64(0x8CB92BA72F3D8DD7)


def order_keys(seeds: NDArray[np.int64], t: NDArray[np.int64], n: int) -> NDArray[np.uint64]:
    """``[K, n]`` pseudo-random keys of the agents; sorting them gives the processing order.

    :param seeds: ``[K]`` each episode's seed; :param t: ``[K]`` its step.
    """
    with np.errstate(over="ignore"):  # uint64 arithmetic wraps, as intended
        z = seeds.astype(np.uint64)[:, None] * _M
        z = z + t.astype(np.uint64)[:, None] * _T + np.arange(n, dtype=np.uint64)[None, :] * _A
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def spot_enemies(
    bt: Battle,
    n_allies: int,
    rows: NDArray[np.int64],
    spotter: NDArray[np.int64],
    seeds: NDArray[np.int64],
    t: NDArray[np.int64],
) -> NDArray[np.int64]:
    """One observation pass of SMACv2's spotting for battles ``rows``, after a step or a reset.

    :param spotter: ``[B, m]`` the ally that spotted each enemy (-1: none); updated in place.
    :param seeds: ``[B]`` the episodes' seeds; :param t: ``[B]`` their steps.
    :return: ``[len(rows), n]`` cut: agent ``a`` is shown no features of the enemies before
        enemy ``cut[k, a]`` (0: it loses none).
    """
    n = n_allies
    hp, pos, ut = bt.hp[rows], bt.pos[rows], bt.utype[rows]
    alive = hp > 0
    m = hp.shape[1] - n
    sp = spotter[rows]
    k = np.arange(len(rows))[:, None]
    # SMACv2's clean-up after a step: the marks of dead spotters and of dead enemies go
    sp = np.where((sp >= 0) & ~alive[k, np.maximum(sp, 0)] | ~alive[:, n:], -1, sp)
    keys = order_keys(seeds[rows], t[rows], n)
    rank = np.argsort(np.argsort(keys, axis=1, kind="stable"), axis=1, kind="stable")  # [K, n]
    d = pos[:, n:, None, :] - pos[:, None, :n, :]  # [K, m, n, 2] enemy - agent
    sq = d * d
    sees = alive[:, None, :n] & (np.sqrt(sq[..., 0] + sq[..., 1]) < SIGHT[ut[:, None, :n]])  # [K, m, n]
    first = np.where(sees, rank[:, None, :], n).min(2)  # [K, m] rank of the first to see it
    who = np.where(sees, rank[:, None, :], n).argmin(2)
    open_ = sp < 0
    sp = np.where(open_ & (first < n), who, sp)
    spotter[rows] = sp
    missing = open_[:, :, None] & alive[:, None, :n] & (rank[:, None, :] < first[:, :, None])  # [K, m, n]
    return np.where(missing, np.arange(1, m + 1)[None, :, None], 0).max(1) if m else np.zeros((len(rows), n), np.int64)
