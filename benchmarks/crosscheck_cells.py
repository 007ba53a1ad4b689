"""The cells of BenchMARL's cross-checks (issue 26): who trains what on which task, for how long.

Data only (no BenchMARL import), so that ``benchmarks/study_crosscheck.py`` can write the results page
where BenchMARL is not installed; ``benchmarks/benchmarl_crosscheck.py`` trains them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

#: SMACv2's MAPPO greedy win rate at 1M steps, mean over seeds (oxwhirl/smacv2's results pickle, as for QMIX).
SMACV2_MAPPO = {"protoss_5_vs_5": 0.24, "terran_5_vs_5": 0.32, "zerg_5_vs_5": 0.19}
#: BenchMARL's QMIX set to Table 2 where it has the knob (ours: caid_algo.common.defaults.TABLE2; balance's 100-step
#: episodes): lr, gamma, gradient-norm clip, epsilon 1.0 -> 0.05 over 50k steps, 8 envs, one update per 8 episodes on
#: 128 episodes' transitions, a hard target copy every 200 episodes (25 updates), 5000 episodes of replay.
MATCHED_QMIX: dict[str, Any] = {
    "lr": 1e-3,
    "gamma": 0.99,
    "clip_grad_norm": True,
    "clip_grad_val": 10.0,
    "exploration_eps_init": 1.0,
    "exploration_eps_end": 0.05,
    "exploration_anneal_frames": 50_000,
    "off_policy_n_envs_per_worker": 8,
    "off_policy_collected_frames_per_batch": 800,
    "off_policy_n_optimizer_steps": 1,
    "off_policy_train_batch_size": 12_800,
    "soft_target_update": False,
    "hard_target_update_frequency": 25,
    "off_policy_memory_size": 500_000,
}
EVAL_EPISODES = 32


@dataclass(frozen=True)
class Cell:
    """One setting: who trains (``"benchmarl"`` or ``"ours"``), on which task, for how many env steps.

    :param task: BenchMARL's ``family/task`` (``cmarl/balance``, ``vmas/balance``), or our task for ``ours``.
    :param experiment: overrides of BenchMARL's experiment config.
    :param eval_every: frames between greedy evaluations (a multiple of both frames-per-batch in use).
    """

    runner: str
    task: str
    algorithm: str
    budget: int
    group: str
    experiment: dict[str, Any] = field(default_factory=dict)
    eval_every: int = 24_000
    checkpoint_every: int = 48_000


CELLS: dict[str, Cell] = {
    "balance__qmix_ours": Cell("ours", "balance", "qmix", 300_000, "qmix"),
    "balance__qmix_benchmarl": Cell("benchmarl", "cmarl/balance", "qmix", 300_000, "qmix"),
    "balance__qmix_benchmarl_matched": Cell("benchmarl", "cmarl/balance", "qmix", 300_000, "qmix", MATCHED_QMIX),
    "balance__mappo_benchmarl": Cell("benchmarl", "cmarl/balance", "mappo", 1_000_000, "fidelity", eval_every=60_000,
                                     checkpoint_every=120_000),
    "vmas_balance__mappo_benchmarl": Cell("benchmarl", "vmas/balance", "mappo", 1_000_000, "fidelity",
                                          eval_every=60_000, checkpoint_every=120_000),
    **{
        f"{race}_5_vs_5__mappo_benchmarl": Cell("benchmarl", f"cmarl/{race}_5_vs_5", "mappo", 1_000_000, "skirmish",
                                                eval_every=60_000, checkpoint_every=120_000)
        for race in ("protoss", "terran", "zerg")
    },
}  # fmt: skip
#: how the results page names each cell
LABELS: dict[str, str] = {
    "balance__qmix_ours": "QMIX, ours (Table 2)",
    "balance__qmix_benchmarl": "QMIX, BenchMARL (its defaults)",
    "balance__qmix_benchmarl_matched": "QMIX, BenchMARL (Table 2 where it has the knob)",
    "balance__mappo_benchmarl": "MAPPO (BenchMARL) on our balance",
    "vmas_balance__mappo_benchmarl": "MAPPO (BenchMARL) on VMAS's balance",
    **{
        f"{race}_5_vs_5__mappo_benchmarl": f"MAPPO (BenchMARL) on our {race}_5_vs_5"
        for race in ("protoss", "terran", "zerg")
    },
}
