"""A run's checkpoints: folders ``step-N`` holding the model, the replay buffer and the run's progress.

Layout (the study's since issue 10, kept so that its checkpoints still resume)::

    <root>/step-000050000/model.zip           # model.save
    <root>/step-000050000/replay_buffer.zip   # model.save_replay_buffer (a zip of .npy arrays, no pickle)
    <root>/step-000050000/progress.json       # {"curve", "train_seconds", "resumes", "next_eval", "segments"}

A folder is written under a hidden temporary name and renamed into place only when whole, so a
kill at any point leaves the previous checkpoint intact; then the older ones are deleted.
Checkpoints written before the buffer file was named for its format hold ``replay_buffer.pkl``
(the same zip of arrays); :func:`replay_file` finds either, so they still resume.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

MODEL, REPLAY, PROGRESS = "model.zip", "replay_buffer.zip", "progress.json"
#: the buffer file's name in checkpoints written before it was named for its format (the same content)
LEGACY_REPLAY = "replay_buffer.pkl"


def replay_file(folder: Path) -> Path:
    """The replay buffer file of checkpoint ``folder``: ``replay_buffer.zip``, or an older checkpoint's ``.pkl``."""
    current = folder / REPLAY
    legacy = folder / LEGACY_REPLAY
    return legacy if legacy.exists() and not current.exists() else current


def new_progress() -> dict[str, Any]:
    """The progress of a run that has not started: no curve point yet, the first evaluation due at step 0,
    no training segment (one per start or resume: the commit that ran it, its steps and seconds)."""
    return {"curve": [], "train_seconds": 0.0, "resumes": 0, "next_eval": 0, "segments": []}


def _step(folder: Path) -> int:
    try:
        return int(folder.name.split("-", 1)[1])
    except (IndexError, ValueError):
        return -1


class Checkpoints:
    """The checkpoint folders ``step-N`` of one run under ``root``; only the newest is kept.

    :param root: the run's folder (created on the first write).
    """

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)

    def newest(self) -> Path | None:
        """:return: the newest whole checkpoint folder, or None."""
        done = sorted((p for p in self.root.glob("step-*") if p.is_dir() and _step(p) >= 0), key=_step)
        return done[-1] if done else None

    def write(self, model: Any, progress: dict[str, Any], replay_buffer: bool = True) -> Path:
        """Save ``model`` (and its replay buffer) and ``progress`` as ``step-<num_timesteps>``, atomically.

        :param replay_buffer: also save the replay buffer (a finished run's last checkpoint needs none).
        :return: the new folder.
        """
        self.root.mkdir(parents=True, exist_ok=True)
        final = self.root / f"step-{model.num_timesteps:09d}"
        tmp = self.root / f".tmp-{final.name}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        model.save(str(tmp / MODEL))
        if replay_buffer and hasattr(model, "save_replay_buffer"):  # on-policy VMIX keeps no buffer
            model.save_replay_buffer(str(tmp / REPLAY))
        (tmp / PROGRESS).write_text(json.dumps(progress))
        if final.exists():  # the same step again (a resumed run that had nothing left to train)
            shutil.rmtree(final)
        os.replace(tmp, final)  # the folder appears whole or not at all
        for old in self.root.glob("step-*"):
            if old != final:
                shutil.rmtree(old, ignore_errors=True)
        return final

    def adopt(self, folder: str | os.PathLike[str]) -> Path:
        """Copy a checkpoint folder from elsewhere (one that Ray Tune restored) in as this run's newest.

        :return: the copy.
        """
        progress = json.loads((Path(folder) / PROGRESS).read_text())
        step = int(progress.get("steps", 0))
        self.root.mkdir(parents=True, exist_ok=True)
        dest = self.root / f"step-{step:09d}"
        tmp = self.root / f".tmp-{dest.name}"
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(folder, tmp)
        shutil.rmtree(dest, ignore_errors=True)
        os.replace(tmp, dest)
        return dest
