"""The one way a run continues in its folder: ``experiments.train --resume``, a sweep's partial run and a
reproduce run left short all come through :func:`resume_trainer`.

The steps, in order, each of which refuses in one line before anything is written: the folder has a ``last``
checkpoint with fewer epochs than asked (or as many, when the run owes the films of recorded episodes); the
numbers-deciding config fields are those of the checkpoint; the folder can be written; the trainer is built,
``progress.csv`` holds intact the rows of the checkpoint's epochs, and the checkpoint restores into the
trainer. Only then is the folder changed: the new total of epochs into ``config.json``, ``progress.csv`` cut
back to the checkpoint's epochs (rows of epochs that run again go), stale checkpoints removed.
"""
from __future__ import annotations

import dataclasses
import os

from blocs.config import Config
from blocs.errors import UsageError
from experiments.runs.layout import CHECKPOINT_DIR, CONFIG_FILE, check_writable, write_config
from experiments.runs.progress import check_progress, keep_progress_rows
from experiments.runs.run_checkpoints import of_run
from experiments.runs.training import announce_env_module, build_trainer, progress_columns


@dataclasses.dataclass(frozen=True)
class Resumed:
    """A run restored from its last checkpoint, ready to train on into its folder."""

    trainer: object
    """The ``agents.trainer.Trainer``, at the checkpoint's epoch."""
    checkpoints: object
    """The folder's ``agents.checkpoint_store.Checkpoints``, to keep saving into."""
    epochs_done: int


def resume_trainer(run_dir: str, config: Config, epochs: int | None = None, on_saved=None,
                   announce: str | None = None) -> Resumed:
    """Restore the run in ``run_dir`` (written with ``config``) from its last checkpoint, to train on to
    ``epochs`` (default: the config's); a run at ``epochs`` already is restored only when it owes films
    (:mod:`experiments.episodes.owed`): it then trains nothing and films them. ``on_saved`` is the store's
    callback after each ``last`` checkpoint; ``announce`` names where the config was read, for the note printed
    before an env module that is not an installed package is imported. The caller holds the folder's
    :class:`~experiments.runs.RunLock`."""
    total = config.epochs if epochs is None else epochs
    resumed = config.replace(epochs=total)  # validates the total
    checkpoints = of_run(run_dir, config, on_saved)
    last = checkpoints.latest("last")
    if last is None:
        raise UsageError(f"{run_dir!r} has no checkpoint to resume from (checkpoints/last.json is missing)")
    if last.epochs_done >= total and not (last.epochs_done == total and owes_films(run_dir, resumed, total)):
        raise UsageError(f"run {run_dir!r} has completed {last.epochs_done} of {total} epochs; pass --epochs TOTAL "
                         f"with TOTAL > {last.epochs_done} to train it further")
    from agents.checkpoint_store import check_config

    check_config(last, config.to_dict(), os.path.join(run_dir, CONFIG_FILE))
    check_writable(run_dir)
    from experiments.runs import provenance

    provenance.check_readable(run_dir)
    if announce is not None:
        announce_env_module(config, announce)
    trainer = build_trainer(resumed, first_reset=False)
    try:
        # progress.csv's columns depend on the baseline's metrics: known once the trainer is built.
        check_progress(run_dir, last.epochs_done, last.env_steps, progress_columns(trainer), config.baseline)
        checkpoints.resume(trainer)
        trainer.first_reset()  # from the restored random state: a reset that fails now changes no file
    except BaseException:
        trainer.close()
        raise
    if total != config.epochs:
        write_config(run_dir, resumed)
    keep_progress_rows(run_dir, last.epochs_done)
    checkpoints.remove_stale()
    return Resumed(trainer, checkpoints, last.epochs_done)


def owes_films(run_dir: str, config: Config, epochs_done: int) -> bool:
    """Whether the run recorded episodes whose films were never written (a resume films them first)."""
    from experiments.episodes.owed import owed_epochs

    return bool(owed_epochs(run_dir, config, epochs_done, os.path.join(run_dir, CHECKPOINT_DIR)))
