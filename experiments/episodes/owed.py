"""The record of a recorded episode, ``videos/epoch-N.json``, and the films a run owes.

The record is written as soon as the episode is played, before the checkpoint after its epoch, with what its
film needs (the seed and the actions) and ``"film": "owed"``; once the GIF is on disk (written whole, then
renamed) the record is written again with ``"film": "done"``, the frame count and the ``replay`` field. So a
run stopped in any way (a SIGKILL too) keeps every recorded episode that has no film yet, and the next
``train --resume`` (or a sweep's ``--resume``) films it. A record without ``"film"`` is an older run's, filmed.

One more episode can be owed with no record at all: the one recorded after the checkpoint's last epoch, when
playing it or writing its record failed (the run then stopped, its ``last`` checkpoint at that epoch). Its
policy is that checkpoint's, so a resume plays it again from its seed; the checkpoint's ``epochs_total`` says
whether that epoch was recorded as its run's last one, when a resume to more epochs makes it a middle one.

No TensorFlow here.
"""
from __future__ import annotations

import contextlib
import json
import os
import re

FILM_OWED = "owed"
FILM_DONE = "done"
RECORD_NAME = re.compile(r"epoch-([0-9]+)\.json")


def episode_record(epoch: int, seed: int, total: float, actions, deterministic: bool) -> dict:
    """The record of an episode played, before its film: enough to film it (seed and actions, with their
    dtype so that the replay steps the env with the very values played)."""
    return {"epoch": epoch, "seed": seed, "return": total, "length": len(actions), "deterministic": deterministic,
            "film": FILM_OWED, "action_dtype": actions.dtype.str, "actions": actions.tolist()}


def filmed_record(record: dict, frames: int, replay: dict) -> dict:
    """``record`` once its film is written."""
    return {**record, "film": FILM_DONE, "frames": frames, "replay": replay}


def record_actions(record: dict):
    """The actions of a record, as the array that was played."""
    import numpy as np

    return np.asarray(record["actions"], dtype=np.dtype(record["action_dtype"]))


def record_path(run_dir: str, epoch: int) -> str:
    from experiments.episodes.videos import video_path

    return video_path(run_dir, epoch, ".json")


def write_record(run_dir: str, record: dict) -> None:
    """Write ``record`` (a temporary file, then renamed: old or new, never half)."""
    from agents.files import write_atomic

    path = record_path(run_dir, record["epoch"])
    with naming(path):
        write_atomic(path, json.dumps(record, indent=2) + "\n")


@contextlib.contextmanager
def naming(path: str):
    """An OSError inside (of a temporary file beside ``path``, say) raised as one naming ``path``."""
    try:
        yield
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), path) from None


def read_records(run_dir: str) -> dict[int, dict]:
    """The records of ``videos/`` that can be read, by epoch (a damaged one is left out: the film strip names
    it)."""
    from experiments.episodes.videos import VIDEOS_DIR

    folder = os.path.join(run_dir, VIDEOS_DIR)
    records = {}
    for name in sorted(os.listdir(folder)) if os.path.isdir(folder) else ():
        match = RECORD_NAME.fullmatch(name)
        if match is None:
            continue
        try:
            with open(os.path.join(folder, name), encoding="utf-8") as f:
                record = json.load(f)
        except (OSError, UnicodeDecodeError, ValueError):
            continue
        if isinstance(record, dict):
            records[int(match.group(1))] = record
    return records


def is_owed(record: dict) -> bool:
    """Whether ``record`` waits for its film and has what making it needs."""
    return record.get("film") == FILM_OWED and isinstance(record.get("actions"), list) \
        and isinstance(record.get("seed"), int) and isinstance(record.get("action_dtype"), str)


def owed_films(run_dir: str, config, epochs_done: int,
               checkpoint_dir: str | None = None) -> tuple[list[dict], int | None]:
    """What a run of ``config`` at ``epochs_done`` epochs owes: the owed records of its completed epochs (a
    record of a later epoch is left over from epochs that run again, and is recorded again), and the epoch
    whose episode must be played again from the checkpoint (``epochs_done - 1`` when it is recorded and has no
    record), or None. That epoch is recorded when it is in the schedule of ``config.epochs`` or in that of the
    total its run trained toward (:func:`trained_total` of ``checkpoint_dir``): the last epoch of a run resumed
    to more epochs is no longer the last one, but was recorded as such."""
    from experiments.episodes.videos import is_recorded

    if config.record_every <= 0:
        return [], None
    records = read_records(run_dir)
    owed = [records[epoch] for epoch in sorted(records) if epoch < epochs_done and is_owed(records[epoch])]
    last = epochs_done - 1
    recorded = any(is_recorded(last, config.record_every, total)
                   for total in (config.epochs, trained_total(checkpoint_dir, epochs_done)))
    again = last if last >= 0 and last not in records and recorded else None
    return owed, again


def trained_total(checkpoint_dir: str | None, epochs_done: int) -> int:
    """The total of epochs the run was training toward when it saved its ``last`` checkpoint (in the folder
    ``checkpoint_dir``) at ``epochs_done`` epochs (a resume to more epochs writes the new total to
    ``config.json`` before it films what is owed); 0 when the checkpoint does not say (an older one, or one that
    cannot be read) or no folder is given."""
    from agents.checkpoint_index import read_index
    from blocs.errors import CheckpointError

    if checkpoint_dir is None:
        return 0
    try:
        data = read_index(checkpoint_dir, "last")
    except CheckpointError:
        return 0
    if data is None or data["epochs_done"] != epochs_done:
        return 0
    return data.get("epochs_total", 0)


def owed_epochs(run_dir: str, config, epochs_done: int, checkpoint_dir: str | None = None) -> list[int]:
    """The epochs of :func:`owed_films`, in order."""
    owed, again = owed_films(run_dir, config, epochs_done, checkpoint_dir)
    return sorted([record["epoch"] for record in owed] + ([again] if again is not None else []))


def epochs_text(epochs) -> str:
    return ", ".join(str(epoch) for epoch in epochs)


def owed_line(epochs) -> str:
    """The line a resume prints before it films what is owed."""
    return f"filming {len(epochs)} owed episode(s): epoch(s) {epochs_text(epochs)}"
