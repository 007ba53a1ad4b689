"""A run as a Ray Tune trial: metrics reported at every evaluation, checkpoints through Tune, the record on the driver.

The trial (:func:`trial`) runs :func:`caid_algo.experiment.run.train_run` with hooks that
report to Tune: every curve point as a result (``steps``, ``return_mean``, the env's metrics),
every checkpoint folder with ``tune.report(..., checkpoint=...)`` (Tune copies it to the
experiment's storage, so a trial restarted on another worker or node finds it there), and at
the end the record as JSON in the last result, with the final model as the last checkpoint.
The driver's :class:`RecordWriter` writes the result file from that last result, once, wherever
the trial ran. A restarted trial resumes from ``tune.get_checkpoint()``; one restored from its
final checkpoint (killed after finishing) reports the saved record again without training.

Ray is imported here only, and only when a sweep runs.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

from caid_algo.experiment.checkpoints import PROGRESS, Checkpoints
from caid_algo.experiment.record import machine, result_path, write_json
from caid_algo.experiment.run import FINAL_MODEL, RunHooks, execute
from caid_algo.experiment.spec import RunSpec

RECORD = "record"  # the key of the last result that carries the record, as JSON text


def spec_of(config: dict[str, Any]) -> RunSpec:
    """The run of a trial's config: ``config["spec"]`` with ``config["hparams"]`` (a search's draws) merged in.

    Searched hyperparameters join the cell's name (``<cell>__lr=0.0005``), so that each draw has
    its own result file.
    """
    data = dict(config["spec"])
    hparams = dict(config.get("hparams") or {})
    if hparams:
        data["algo_kwargs"] = {**data.get("algo_kwargs", {}), **hparams}
        tag = "__".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in sorted(hparams.items()))
        spec = RunSpec.from_dict(data)
        return RunSpec.from_dict({**data, "cell": f"{spec.cell}__{tag}"})
    return RunSpec.from_dict(data)


class TuneHooks(RunHooks):
    """Reports a run's curve points and checkpoints to Ray Tune.

    What happens at the budget is reported once, with the record: a scheduler whose ``max_t`` is
    the budget (ASHA) stops a trial at its first result there, which must then carry the record.

    :param budget: the run's budget in env steps.
    :param last: the latest curve point so far (a resumed trial's).
    """

    def __init__(self, budget: int, last: dict[str, Any] | None = None) -> None:
        self.budget = budget
        self.last: dict[str, Any] = dict(last or {})  # every result repeats the latest curve point (ASHA needs one)

    def on_evaluation(self, steps: int, metrics: dict[str, float]) -> None:
        from ray import tune

        self.last = {**metrics, "steps": steps}
        if steps < self.budget:
            tune.report(self.last)

    def on_checkpoint(self, folder: Path, steps: int) -> None:
        from ray import tune

        if steps >= self.budget:
            return
        tune.report({**self.last, "steps": steps}, checkpoint=tune.Checkpoint.from_directory(str(folder)))

    def on_finished(self, folder: Path, record: dict[str, Any]) -> None:
        from ray import tune

        final = folder / "final"
        shutil.rmtree(final, ignore_errors=True)
        final.mkdir(parents=True)
        if (folder / FINAL_MODEL).exists():
            shutil.copy2(folder / FINAL_MODEL, final / FINAL_MODEL)
        (final / PROGRESS).write_text(json.dumps({"steps": record["steps"], RECORD: record}))
        metrics = {**self.last, "steps": record["steps"], RECORD: json.dumps(record),
                   "final_train_return_mean": record["final_train"]["return_mean"],
                   "final_test_return_mean": record["final_test"]["return_mean"]}  # fmt: skip
        tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(str(final)))


def trial(config: dict[str, Any]) -> None:
    """Ray Tune's function trainable: one run, resumed from Tune's checkpoint where the trial was restarted.

    :param config: ``{"spec": RunSpec.to_dict(), "hparams": {...}, "commit": str, "torch_threads": int}``.
    """
    from ray import tune

    spec = spec_of(config)
    root = Path(tempfile.mkdtemp(prefix="cmarl-trial-"))
    ckpts = Checkpoints(root / spec.name)
    last: dict[str, Any] = {}
    restored = tune.get_checkpoint()
    if restored is not None:
        with restored.as_directory() as folder:
            progress = json.loads((Path(folder) / PROGRESS).read_text())
            if RECORD in progress:  # finished before the worker died: report the same record again
                last = {"steps": progress["steps"]}
            else:
                last = {**(progress["curve"][-1] if progress["curve"] else {}), "steps": progress["steps"]}
            ckpts.adopt(folder)
            if (Path(folder) / FINAL_MODEL).exists():  # where on_finished looks for it
                shutil.copy2(Path(folder) / FINAL_MODEL, ckpts.root / FINAL_MODEL)
    try:
        hooks = TuneHooks(spec.budget, last)
        execute(spec, None, root, commit=config.get("commit"), machine_name=machine(), hooks=hooks,
                torch_threads=config.get("torch_threads", 1))  # fmt: skip
    finally:
        shutil.rmtree(root, ignore_errors=True)


def record_writer(results: str | Path) -> Any:
    """A Tune callback, on the driver, that writes each finished trial's record to ``<results>/<run>.json`` once."""
    from ray import tune

    class RecordWriter(tune.Callback):
        def __init__(self) -> None:
            self.written: list[Path] = []

        def on_trial_result(self, iteration: int, trials: list[Any], trial: Any, result: dict[str, Any],
                            **info: Any) -> None:  # fmt: skip
            if RECORD not in result:
                return
            record = json.loads(result[RECORD])
            out = result_path(results, record["run"])
            if out not in self.written:
                Path(results).mkdir(parents=True, exist_ok=True)
                write_json(out, record)
                self.written.append(out)

    return RecordWriter()
