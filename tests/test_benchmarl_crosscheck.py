"""``benchmarks/benchmarl_crosscheck.py``'s resume bookkeeping: which checkpoint it resumes from and when it refuses."""

import importlib.util
import json
import multiprocessing
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_start_method = multiprocessing.get_start_method(allow_none=True)
pytest.importorskip("torchrl")
pytest.importorskip("hydra")
try:
    import cmarl_envs.benchmarl  # noqa: F401
except ImportError as e:
    pytest.skip(f"cmarl_envs.benchmarl does not import ({e})", allow_module_level=True)
multiprocessing.set_start_method(_start_method, force=True)  # importing torchrl sets "spawn"

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning", "ignore::FutureWarning")


@pytest.fixture(scope="module")
def xc():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    path = ROOT / "benchmarks" / "benchmarl_crosscheck.py"
    spec = importlib.util.spec_from_file_location("benchmarl_crosscheck", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def test_checkpoints_sort_by_frames_not_by_name(xc, tmp_path):
    folder = tmp_path / "run" / "exp" / "checkpoints"
    folder.mkdir(parents=True)
    for frames in (48_000, 120_000, 96_000):
        (folder / f"checkpoint_{frames}.pt").write_bytes(b"")
    assert [p.stem for p in xc.checkpoints(tmp_path / "run")] == [f"checkpoint_{f}" for f in (48_000, 96_000, 120_000)]


def test_a_folder_resumes_only_under_its_own_settings(xc, tmp_path):
    cell = xc.CELLS["balance__mappo_benchmarl"]
    fingerprints = xc.config_fingerprints(cell)
    assert set(fingerprints) == {"task", "algorithm", "experiment", "model"}
    assert xc.config_fingerprints(xc.CELLS["vmas_balance__mappo_benchmarl"])["task"] != fingerprints["task"]
    settings = {"cell": "balance__mappo_benchmarl", "seed": 0, "budget": 1000, "configs": fingerprints}
    folder = tmp_path / "run"
    folder.mkdir()
    xc.check_resumable(folder, settings)  # an empty folder: its settings are recorded
    assert json.loads((folder / "cmarl_settings.json").read_text()) == settings
    xc.check_resumable(folder, settings)
    with pytest.raises(SystemExit, match="budget=1000.*budget=2000"):
        xc.check_resumable(folder, {**settings, "budget": 2000})
    with pytest.raises(SystemExit, match="configs"):
        xc.check_resumable(folder, {**settings, "configs": {**fingerprints, "task": "0" * 64}})
    # a folder recorded before the configs were: checked on what it recorded
    old = {k: v for k, v in settings.items() if k != "configs"}
    (folder / "cmarl_settings.json").write_text(json.dumps(old))
    xc.check_resumable(folder, settings)
    other = tmp_path / "unknown"
    (other / "exp").mkdir(parents=True)
    with pytest.raises(SystemExit, match="unknown settings"):
        xc.check_resumable(other, settings)


def test_a_truncated_newest_checkpoint_falls_back_to_the_one_before(xc, tmp_path, monkeypatch):
    """BenchMARL's torch.save is not atomic; the older files a restore forgot are pruned to its two."""
    import benchmarl.experiment

    folder = tmp_path / "run"
    saved = folder / "exp" / "checkpoints"
    saved.mkdir(parents=True)
    for frames in (6_000, 12_000, 18_000):
        (saved / f"checkpoint_{frames}.pt").write_bytes(b"")
    tried = []

    class Experiment:  # BenchMARL's, as far as the restore goes: a truncated zip fails in torch.load
        def __init__(self, config, **kwargs):
            tried.append(Path(config.restore_file).name)
            if config.restore_file.endswith("_18000.pt"):
                raise RuntimeError("PytorchStreamReader failed reading zip archive: failed finding central directory")
            self.restored = config.restore_file

    monkeypatch.setattr(benchmarl.experiment, "Experiment", Experiment)
    experiment = xc.benchmarl_experiment(xc.CELLS["balance__mappo_benchmarl"], 0, 1_000_000, folder, xc.Curve())
    assert tried == ["checkpoint_18000.pt", "checkpoint_12000.pt"]
    assert experiment.restored.endswith("checkpoint_12000.pt")
    assert [p.name for p in xc.checkpoints(folder)] == ["checkpoint_12000.pt", "checkpoint_18000.pt"]
    (saved / "checkpoint_12000.pt").unlink()  # no older file left: the error is the caller's
    with pytest.raises(RuntimeError, match="PytorchStreamReader"):
        xc.benchmarl_experiment(xc.CELLS["balance__mappo_benchmarl"], 0, 1_000_000, folder, xc.Curve())
