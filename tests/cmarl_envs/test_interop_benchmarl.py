"""Consumer: BenchMARL's ``cmarl`` task family (``cmarl_envs.benchmarl``, the ``benchmarl`` extra), at a tiny budget."""

from __future__ import annotations

import multiprocessing

import pytest

_start_method = multiprocessing.get_start_method(allow_none=True)
pytest.importorskip("torchrl")
pytest.importorskip("hydra")
try:  # BenchMARL absent (it comes --no-deps beside the `benchmarl` extra), or one that does not import here
    import cmarl_envs.benchmarl  # noqa: F401
except ImportError as e:
    pytest.skip(f"cmarl_envs.benchmarl does not import ({e})", allow_module_level=True)
# importing torchrl sets the process-wide start method to "spawn"; the rest of the suite expects the default
multiprocessing.set_start_method(_start_method, force=True)

import yaml  # noqa: E402
from benchmarl.algorithms import MappoConfig, QmixConfig  # noqa: E402
from benchmarl.environments import task_config_registry  # noqa: E402
from benchmarl.experiment import Experiment, ExperimentConfig  # noqa: E402
from benchmarl.models.mlp import MlpConfig  # noqa: E402

import cmarl_envs  # noqa: E402
from cmarl_envs.benchmarl import CmarlTask, task_yaml  # noqa: E402
from cmarl_envs.benchmarl.run import main as run_main  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning", "ignore::FutureWarning")


def test_every_task_has_a_member_a_yaml_and_a_registry_entry():
    assert [t.name.lower() for t in CmarlTask] == cmarl_envs.list_envs()
    for task in CmarlTask:
        name = task.name.lower()
        config = yaml.safe_load(task_yaml(name).read_text())
        assert config["max_cycles"] >= 1 and config["context_distribution"] == "train", name
        assert task_config_registry[f"cmarl/{name}"] is task


def _config(tmp_path, evaluation: bool) -> ExperimentConfig:
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = 200
    cfg.on_policy_collected_frames_per_batch = cfg.off_policy_collected_frames_per_batch = 100
    cfg.on_policy_n_envs_per_worker = cfg.off_policy_n_envs_per_worker = 4
    cfg.on_policy_minibatch_size, cfg.on_policy_n_minibatch_iters = 50, 1
    cfg.off_policy_train_batch_size, cfg.off_policy_n_optimizer_steps = 32, 1
    cfg.off_policy_init_random_frames = 0
    cfg.off_policy_memory_size = 1_000  # not BenchMARL's 1M-frame buffer
    cfg.evaluation, cfg.evaluation_interval, cfg.evaluation_episodes = evaluation, 100, 2
    cfg.loggers, cfg.render, cfg.checkpoint_at_end = [], False, False
    cfg.save_folder = str(tmp_path)
    return cfg


@pytest.mark.parametrize(
    ("name", "algorithm", "evaluation"),
    [("balance", MappoConfig, True), ("balance", QmixConfig, False), ("protoss_5_vs_5", MappoConfig, False)],
)
def test_benchmarl_learns_on_our_tasks(tmp_path, name, algorithm, evaluation):
    task = getattr(CmarlTask, name.upper()).get_from_yaml()
    task.config["max_cycles"] = 25  # episodes end inside the budget
    experiment = Experiment(
        task=task,
        algorithm_config=algorithm.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=_config(tmp_path, evaluation),
    )
    experiment.run()
    assert experiment.total_frames == 200
    assert experiment.max_steps == 25


def test_hydra_run_path_qmix_on_protoss(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    overrides = {
        "task.max_cycles": 25,
        "experiment.max_n_frames": 200,
        "experiment.off_policy_collected_frames_per_batch": 100,
        "experiment.off_policy_n_envs_per_worker": 4,
        "experiment.off_policy_train_batch_size": 32,
        "experiment.off_policy_n_optimizer_steps": 1,
        "experiment.off_policy_memory_size": 1000,
        "experiment.loggers": "[]",
        "experiment.evaluation": "false",
        "experiment.checkpoint_at_end": "false",
        "experiment.save_folder": str(tmp_path),
        "experiment.sampling_device": "cpu",
        "experiment.train_device": "cpu",
        "experiment.buffer_device": "cpu",
    }
    monkeypatch.setattr("sys.argv", ["run"])
    run_main(["algorithm=qmix", "task=cmarl/protoss_5_vs_5", *(f"{k}={v}" for k, v in overrides.items())])
    assert list(tmp_path.glob("qmix_protoss_5_vs_5_mlp__*")), "the experiment ran and made its folder"


def test_experiment_seeds_get_disjoint_episode_streams():
    """Env ``i`` of seed ``s`` is seeded ``s * num_envs + i``: seed 1 is not seed 0 shifted by one env."""
    task = CmarlTask.BALANCE.get_from_yaml()
    first = {s: task.get_env_fun(4, False, s, "cpu")().reset() for s in (0, 1)}
    obs = {s: td["agents", "observation"] for s, td in first.items()}
    assert not (obs[1][0] == obs[0][1]).all(), "seed 1's env 0 replays seed 0's env 1"
    same = cmarl_envs.torchrl.make_torchrl_env("balance", 4, seed=0, **task.config).reset()
    assert (same["agents", "observation"] == obs[0]).all(), "seed 0 is make_torchrl_env's seed 0"


def test_hydra_flags_may_end_the_command_line(capsys, monkeypatch):
    monkeypatch.setattr("sys.argv", ["run"])
    run_main(["algorithm=mappo", "task=cmarl/balance", "--cfg", "job"])  # prints the config, runs nothing
    assert "max_cycles" in capsys.readouterr().out, "hydra printed the composed config"
