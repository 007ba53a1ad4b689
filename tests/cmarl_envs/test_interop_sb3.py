"""Consumer: SuperSuit + SB3 PPO (``examples/sb3_ppo_supersuit.py``) for a few hundred agent-steps, one env per family.

The physics tasks' discrete and continuous runs are in ``test_clients.py``; here the masked
families run through the example's ``masked_actions="noop"`` env, which SB3's unmasked
``MlpPolicy`` needs.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("supersuit")
pytest.importorskip("stable_baselines3")

from test_clients import load_example  # noqa: E402

FAMILIES = {"balance": 10, "protoss_5_vs_5": 10, "traffic_grid3x4": 4}  # max_cycles: short episodes


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("name", FAMILIES)
def test_supersuit_sb3_ppo_runs_on_each_family(name):
    example = load_example("sb3_ppo_supersuit")
    venv = example.make_vec_env(name, 1, seed=0, max_cycles=FAMILIES[name])
    model = example.build_model(venv, seed=0, n_steps=16, batch_size=64, n_epochs=1)
    model.learn(200)
    assert model.num_timesteps >= 200
    assert model.ep_info_buffer and all(np.isfinite(ep["r"]) for ep in model.ep_info_buffer)  # VecMonitor's episode
    venv.close()
    returns = example.evaluate(name, example.model_policy(model), 1, seed=1, max_cycles=FAMILIES[name])
    assert np.isfinite(returns).all()


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_the_example_runs_on_protoss_5_vs_5(tmp_path):
    example = load_example("sb3_ppo_supersuit")
    args = ["--task", "protoss_5_vs_5", "--timesteps", "200", "--n-envs", "1", "--eval-episodes", "1"]
    assert example.main([*args, "--out", str(tmp_path / "ppo.zip")]) == 0
    assert (tmp_path / "ppo.zip").exists()
