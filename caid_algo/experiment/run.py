"""One run: train (or resume) with periodic checkpoints, an evaluation curve, a final evaluation, a result record.

The one implementation behind ``benchmarks/study.py``, ``python -m caid_algo.train`` and every
``python -m caid_algo.sweep`` trial:

- the model trains on ``"train"`` contexts, in chunks that end at each checkpoint step (``learn``
  with ``reset_num_timesteps=False`` continues where the previous chunk stopped, so chunking
  changes nothing);
- every ``eval_every`` steps a greedy evaluation on ``"train"`` contexts (seed :data:`EVAL_SEED`)
  adds a curve point;
- a checkpoint (:class:`~caid_algo.experiment.checkpoints.Checkpoints`) holds the model, its
  replay buffer and the progress; a restarted run resumes from the newest. With ``n_envs=1``
  the chunk ends at an episode boundary and the resume is exact (the result equals an
  uninterrupted run's); with several envs the episodes in progress are lost and the env resets
  are reseeded (a new seed per resume, so the resumed run does not replay its first contexts);
- at the end, greedy evaluations on ``"train"`` (:data:`FINAL_SEED`) and ``"test"``
  (:data:`TEST_SEED`) contexts, the final model ``final.zip`` beside the checkpoints, the record.

A run that spans sessions can span commits: the record's ``segments`` list, for each start or
resume, the commit that trained it, the steps it went from and to, and its training seconds (the
steps after its last checkpoint, lost with the process, are not in it). A resume from a checkpoint
written before segments were recorded starts the list with one segment of commit ``None``.
"""

from __future__ import annotations

import json
import shutil
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np

from caid_algo.experiment.checkpoints import MODEL, PROGRESS, Checkpoints, new_progress, replay_file
from caid_algo.experiment.record import machine, make_record, result_path, source_commit, write_json
from caid_algo.experiment.spec import RANDOM, RunSpec

EVAL_SEED, FINAL_SEED, TEST_SEED = 10_000, 10_001, 20_000
#: a resumed run's env resets start from ``seed + RESEED * resumes`` (a prime, far from any seed a user picks)
RESEED = 1_000_003
FINAL_MODEL = "final.zip"


class RunHooks:
    """What a caller sees of a run while it trains (a sweep reports to Ray Tune here); the default does nothing."""

    def on_evaluation(self, steps: int, metrics: dict[str, float]) -> None:
        """A curve point was taken at ``steps``."""

    def on_checkpoint(self, folder: Path, steps: int) -> None:
        """A checkpoint was written to ``folder`` (it stays there until the next one)."""

    def on_finished(self, folder: Path, record: dict[str, Any]) -> None:
        """The run finished; ``folder`` is its last checkpoint (with the final model), ``record`` its result."""


class InterruptWatch(RunHooks):
    """Hooks that raise a Ctrl-C again at the run's next curve point or checkpoint; a context manager.

    Python raises ``KeyboardInterrupt`` wherever the signal lands. That can be inside Python code a C
    library calls back (pymunk frees a space from a cffi finaliser), where cffi prints the exception and
    drops it, and the run would go on to its end as if never interrupted. Inside ``with`` the watch
    remembers the signal, and its hooks raise it again where training can stop cleanly.
    """

    def __init__(self) -> None:
        self.interrupted = False
        self._previous: Any = None

    def _handler(self, signum: int, frame: Any) -> None:
        self.interrupted = True
        raise KeyboardInterrupt

    def check(self) -> None:
        """Raise ``KeyboardInterrupt`` if a Ctrl-C came (and was swallowed) since ``with`` began."""
        if self.interrupted:
            raise KeyboardInterrupt

    def on_evaluation(self, steps: int, metrics: dict[str, float]) -> None:
        self.check()

    def on_checkpoint(self, folder: Path, steps: int) -> None:
        self.check()

    def __enter__(self) -> InterruptWatch:
        self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *_: Any) -> None:
        signal.signal(signal.SIGINT, self._previous)


def make_vec(spec: RunSpec, distribution: str, n_envs: int | None = None) -> Any:
    """``n_envs`` (default ``spec.n_envs``) copies of the task on ``distribution`` contexts, one vector env."""
    import gymnasium

    import cmarl_envs  # noqa: F401  (registers the ids)

    n = spec.n_envs if n_envs is None else n_envs
    return gymnasium.make_vec(spec.env_id, num_envs=n, context_distribution=distribution, **spec.env_kwargs)


def random_policy(env: Any, episodes: int, seed: int) -> dict[str, float]:
    """The mean of every scalar episode statistic of uniformly random allowed actions on ``env``."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    stats: list[dict[str, float]] = []
    running = np.zeros(env.num_envs)
    while len(stats) < episodes:
        mask = obs["action_mask"]
        obs, reward, term, trunc, infos = env.step((rng.random(mask.shape) * mask).argmax(-1))
        running += reward
        for b in np.flatnonzero(term | trunc):
            ep = infos.get("cmarl_episode", {})
            row = {k: float(v[b]) for k, v in ep.items() if not k.startswith("_") and np.ndim(v[b]) == 0}
            stats.append({**row, "return": float(running[b])})
            running[b] = 0.0
    return {f"{k}_mean": float(np.mean([s[k] for s in stats[:episodes]])) for k in stats[0]}


#: the spec fields a run's training depends on; a checkpoint resumes only under the same (the budget may grow)
TRAINED_WITH = ("algo", "env_id", "seed", "env_kwargs", "algo_kwargs", "n_envs")


def trained_with(spec: RunSpec) -> dict[str, Any]:
    """``spec``'s :data:`TRAINED_WITH` fields, as a checkpoint's progress records them (JSON's types)."""
    return json.loads(json.dumps({k: getattr(spec, k) for k in TRAINED_WITH}, default=str))


def check_trained_with(spec: RunSpec, folder: Path, saved: dict[str, Any] | None) -> None:
    """Refuse to resume a checkpoint made under other settings (one of before they were recorded passes)."""
    if saved is None:
        return
    asked = trained_with(spec)
    differ = [k for k in TRAINED_WITH if k in saved and saved[k] != asked[k]]
    if differ:
        raise ValueError(
            f"{spec.name}: checkpoint {folder} was trained with "
            + ", ".join(f"{k}={saved[k]!r}" for k in differ)
            + "; this run asks for "
            + ", ".join(f"{k}={asked[k]!r}" for k in differ)
            + ": give the run another cell name, or delete the folder to start it afresh"
        )


def _resume(spec: RunSpec, ckpts: Checkpoints, algo_cls: type, env: Any) -> tuple[Any, dict[str, Any]]:
    """The model and progress of the newest checkpoint, or ``(None, new progress)``; an unreadable one is deleted,
    one trained under other settings refused (:func:`check_trained_with`)."""
    newest = ckpts.newest()
    if newest is None:
        return None, new_progress()
    try:
        progress = json.loads((newest / PROGRESS).read_text())
    except (OSError, ValueError) as err:
        return _discard(spec, newest, err)
    check_trained_with(spec, newest, progress.get("trained_with"))
    if "record" in progress:  # the run had finished: its final model is the checkpoint's
        return None, progress
    try:
        model = algo_cls.load(str(newest / MODEL), env=env)
        if hasattr(model, "load_replay_buffer"):  # on-policy VMIX keeps no buffer
            model.load_replay_buffer(str(replay_file(newest)))
    except (OSError, ValueError, KeyError) as err:  # e.g. a checkpoint of an older model-file format
        return _discard(spec, newest, err)
    progress["resumes"] += 1
    # the env resets restart from a seed (unless the save fell on an episode boundary with one env, where the
    # resume is exact and ignores it): a new one, so that the resumed run does not replay its first contexts
    model.seed = spec.seed + RESEED * progress["resumes"]
    print(f"{spec.name}: resuming at {model.num_timesteps:,} steps from {newest}", flush=True)
    return model, progress


def _discard(spec: RunSpec, folder: Path, err: Exception) -> tuple[None, dict[str, Any]]:
    print(f"{spec.name}: cannot resume from {folder} ({err}); deleting it and starting over", flush=True)
    shutil.rmtree(folder)
    return None, new_progress()


def _curve_callback(model: Any, spec: RunSpec, progress: dict[str, Any], eval_env: Any, hooks: RunHooks) -> Any:
    """An SB3 callback that adds a curve point whenever ``progress["next_eval"]`` is reached."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Curve(BaseCallback):
        def _on_step(self) -> bool:
            steps = self.num_timesteps
            if steps >= progress["next_eval"]:
                progress["next_eval"] += spec.eval_every
                point = {"steps": steps, **model.evaluate(spec.eval_episodes, env=eval_env, seed=EVAL_SEED)}
                progress["curve"].append(point)
                hooks.on_evaluation(steps, point)
            return True

    return Curve()


def train_run(
    spec: RunSpec,
    ckpts: Checkpoints,
    hooks: RunHooks | None = None,
    *,
    torch_threads: int | None = 1,
    tensorboard_log: str | None = None,
    verbose: int = 0,
    device: str = "auto",
    commit: str | None = None,
) -> dict[str, Any]:
    """Train (or resume from ``ckpts``) the run ``spec`` and return its outcome (the record less its header).

    :param spec: the run (``spec.algo`` not ``"random"``).
    :param ckpts: the run's checkpoint folders; the newest is resumed.
    :param hooks: told of every curve point and checkpoint.
    :param torch_threads: ``torch.set_num_threads`` (None leaves torch's default).
    :param tensorboard_log: tensorboard folder (also for a resumed run).
    :param verbose: the model's verbosity (1 prints SB3's table).
    :param device: where the networks go.
    :param commit: the commit this segment of the run trains with (default
        :func:`~caid_algo.experiment.record.source_commit`).
    :return: ``steps, train_seconds, resumes, segments, curve, final_train, final_test, torch, hparams``.
    """
    import torch

    import caid_algo

    hooks = hooks or RunHooks()
    if torch_threads is not None:
        torch.set_num_threads(torch_threads)
    algo_cls = getattr(caid_algo, spec.algo)
    # every env is built before the model: building one may draw from the global generators, which the model seeds
    # (and a resume restores), so an uninterrupted and a resumed run see the same draws
    train_env, eval_env, test_env = make_vec(spec, "train"), make_vec(spec, "train"), make_vec(spec, "test")
    model, progress = _resume(spec, ckpts, algo_cls, train_env)
    progress["trained_with"] = trained_with(spec)
    if "record" in progress:
        for env in (train_env, eval_env, test_env):
            env.close()
        return {k: v for k, v in progress["record"].items() if k in _OUTCOME}
    if model is None:
        model = algo_cls(train_env, seed=spec.seed, tensorboard_log=tensorboard_log, verbose=verbose, device=device,
                         **spec.algo_kwargs)  # fmt: skip
    else:
        model.tensorboard_log, model.verbose = tensorboard_log, verbose
    if "segments" not in progress:  # a checkpoint written before segments were recorded
        progress["segments"] = [_segment(None, 0, model.num_timesteps, progress["train_seconds"])]
    segment = _segment(commit or source_commit(), model.num_timesteps, model.num_timesteps, 0.0)
    progress["segments"].append(segment)
    segment_start, seconds_before = time.perf_counter(), progress["train_seconds"]
    curve = _curve_callback(model, spec, progress, eval_env, hooks)
    tb_name = f"{spec.name}"
    while model.num_timesteps < spec.budget:
        next_ckpt = (model.num_timesteps // spec.checkpoint_every + 1) * spec.checkpoint_every
        model.learn(min(next_ckpt, spec.budget) - model.num_timesteps, callback=curve, tb_log_name=tb_name,
                    reset_num_timesteps=False)  # fmt: skip
        if model.num_timesteps >= next_ckpt:  # also at the budget when it is a checkpoint step: a longer rerun resumes
            segment.update(to_steps=model.num_timesteps, train_seconds=time.perf_counter() - segment_start)
            progress["steps"] = model.num_timesteps
            progress["train_seconds"] = seconds_before + segment["train_seconds"]
            hooks.on_checkpoint(ckpts.write(model, progress), model.num_timesteps)
    segment.update(to_steps=model.num_timesteps, train_seconds=time.perf_counter() - segment_start)
    train_seconds = seconds_before + segment["train_seconds"]
    point = {"steps": model.num_timesteps, **model.evaluate(spec.eval_episodes, env=eval_env, seed=EVAL_SEED)}
    # the curve ends with the final model's point; when the budget is a multiple of eval_every the callback took
    # one at this step already (before any update that followed it), and a step gets one point, not two
    if progress["curve"] and progress["curve"][-1]["steps"] == point["steps"]:
        progress["curve"].pop()
    progress["curve"].append(point)
    hooks.on_evaluation(model.num_timesteps, point)
    final_train = model.evaluate(spec.final_episodes, env=eval_env, seed=FINAL_SEED)
    final_test = model.evaluate(spec.final_episodes, env=test_env, seed=TEST_SEED)
    ckpts.root.mkdir(parents=True, exist_ok=True)  # a run shorter than checkpoint_every has written no checkpoint
    model.save(str(ckpts.root / FINAL_MODEL))
    for env in (train_env, eval_env, test_env):
        env.close()
    return {
        "steps": model.num_timesteps, "train_seconds": train_seconds, "resumes": progress["resumes"],
        "segments": progress["segments"], "curve": progress["curve"], "final_train": final_train,
        "final_test": final_test, "torch": torch.__version__, "hparams": model.hparams,
    }  # fmt: skip


_OUTCOME = ("steps", "train_seconds", "resumes", "segments", "curve", "final_train", "final_test", "torch", "hparams")


def _segment(commit: str | None, from_steps: int, to_steps: int, seconds: float) -> dict[str, Any]:
    """One start or resume of a run: the commit it trained with, the steps it covered, its training seconds."""
    return {"commit": commit, "from_steps": from_steps, "to_steps": to_steps, "train_seconds": seconds}


def random_run(spec: RunSpec) -> dict[str, Any]:
    """The outcome of uniformly random allowed actions (no training): the final evaluations, one curve point."""
    envs = make_vec(spec, "train"), make_vec(spec, "test")
    final_train = random_policy(envs[0], spec.final_episodes, FINAL_SEED + spec.seed)
    final_test = random_policy(envs[1], spec.final_episodes, TEST_SEED + spec.seed)
    for env in envs:
        env.close()
    return {"steps": 0, "train_seconds": 0.0, "resumes": 0, "segments": [], "curve": [{"steps": 0, **final_train}],
            "final_train": final_train, "final_test": final_test, "torch": "", "hparams": {}}  # fmt: skip


def execute(
    spec: RunSpec,
    results: str | Path | None,
    checkpoints: str | Path,
    *,
    commit: str | None = None,
    machine_name: str | None = None,
    hooks: RunHooks | None = None,
    **train_options: Any,
) -> dict[str, Any]:
    """Run ``spec`` to its end (resuming from ``<checkpoints>/<run>``) and write ``<results>/<run>.json``.

    :param results: the folder of result files (None: write none, the caller records the result).
    :param checkpoints: the checkpoint root; the run's folder is ``<checkpoints>/<spec.name>``.
    :param commit: the commit recorded (default :func:`~caid_algo.experiment.record.source_commit`).
    :param machine_name: the machine recorded (default :func:`~caid_algo.experiment.record.machine`).
    :param hooks: told of every curve point and checkpoint, and of the end.
    :param train_options: passed to :func:`train_run` (``torch_threads``, ``tensorboard_log``, ``verbose``,
        ``device``).
    :return: the record.
    """
    ckpts = Checkpoints(Path(checkpoints) / spec.name)
    commit = commit or source_commit()
    outcome = random_run(spec) if spec.algo == RANDOM else train_run(spec, ckpts, hooks, commit=commit, **train_options)
    record = make_record(spec, outcome, commit, machine_name or machine())
    if hooks is not None:
        hooks.on_finished(ckpts.root, record)
    if results is not None:
        Path(results).mkdir(parents=True, exist_ok=True)
        write_json(result_path(results, spec.name), record)
    return record
