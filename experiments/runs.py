"""Run folders: ``<logdir>/<experiment>/<run>/`` with events, ``config.json``, ``progress.csv``, ``checkpoints/``."""
from __future__ import annotations

import csv
import dataclasses
import datetime
import io
import os

from blocs.config import Config
from blocs.errors import ConfigError, UsageError
from blocs.files import write_atomic

CONFIG_FILE = "config.json"
PROGRESS_FILE = "progress.csv"
CHECKPOINT_DIR = "checkpoints"


def default_run_name(config: Config) -> str:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return f"{stamp}-seed{config.seed}"


def create_run_dir(logdir: str, experiment: str, run_name: str) -> str:
    """Make a new, empty run folder; an existing one is never reused (``-1``, ``-2``... suffixes)."""
    parent = os.path.join(logdir, experiment)
    try:
        os.makedirs(parent, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create log folder {parent!r}: {exc.strerror}; pass a writable --logdir") from None
    candidate, suffix = run_name, 0
    while True:
        path = os.path.join(parent, candidate)
        try:
            os.mkdir(path)  # atomic: fails if another process made it first
            return path
        except FileExistsError:
            suffix += 1
            candidate = f"{run_name}-{suffix}"
        except OSError as exc:
            raise UsageError(f"cannot create run folder {path!r}: {exc.strerror}") from None


def write_config(run_dir: str, config: Config) -> str:
    """Write ``config.json`` through a temporary file and a rename, so it is never half-written."""
    path = os.path.join(run_dir, CONFIG_FILE)
    write_atomic(path, config.to_json())
    return path


def read_config(run_dir: str) -> Config:
    """The config a run folder was written with; UsageError naming the file when it is missing or bad."""
    path = os.path.join(run_dir, CONFIG_FILE)
    if not os.path.isdir(run_dir):
        raise UsageError(f"run folder {run_dir!r} does not exist; pass a folder such as tb_logs/<experiment>/<run>")
    if not os.path.isfile(path):
        raise UsageError(f"{run_dir!r} has no {CONFIG_FILE}; pass a run folder written by experiments.train")
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"cannot read {path!r} ({exc})") from None
    try:
        return Config.from_json(text)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def keep_progress_rows(run_dir: str, epochs: int) -> None:
    """Cut ``progress.csv`` back to its header and the rows of epochs ``0 .. epochs-1`` (write-then-rename).

    A run resumed from a checkpoint older than its last logged row (``checkpoint_every`` > 1, or a crash
    between the row and the checkpoint) runs those epochs again; their old rows go, so none is doubled.
    """
    path = os.path.join(run_dir, PROGRESS_FILE)
    if not os.path.exists(path):
        return
    with open(path, encoding="utf-8", newline="") as f:
        text = f.read()
    lines = text.splitlines(keepends=True)
    if not lines:
        return
    kept = [lines[0]]
    for line in lines[1:]:
        if not line.endswith("\n"):
            break  # an incomplete last row
        fields = next(csv.reader(io.StringIO(line)))
        if not fields or not fields[0].isdigit() or int(fields[0]) >= epochs:
            break
        kept.append(line)
    if len(kept) != len(lines):
        write_atomic(path, "".join(kept))


def progress_numbers(run_dir: str) -> list[dict]:
    """The ``return_mean`` and ``env_steps`` of every row of a run folder's ``progress.csv``, as numbers."""
    with open(os.path.join(run_dir, PROGRESS_FILE), newline="", encoding="utf-8") as f:
        return [{"return_mean": float(row["return_mean"]), "env_steps": int(float(row["env_steps"])),
                 "epoch": int(row["epoch"])} for row in csv.DictReader(f)]


class RunLock:
    """An exclusive lock on a run folder while it trains, so two processes never append to the same run.

    The lock is an ``flock`` on the folder itself: nothing is written, and it goes away with the process.
    """

    def __init__(self, run_dir: str):
        import fcntl

        self._fd = os.open(run_dir, os.O_RDONLY)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(self._fd)
            raise UsageError(f"run folder {run_dir!r} is being trained by another process; wait for it to end") \
                from None

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


@dataclasses.dataclass(frozen=True)
class RunOutcome:
    """What one training run into a folder ended with."""

    epochs: int
    """Completed epochs (all of them are in ``progress.csv`` and the checkpoint)."""
    env_steps: int
    train_seconds: float
    interrupted: bool
    """True when Ctrl-C stopped the run; the completed epochs are kept."""
    rows: tuple
    """The progress rows of the completed epochs."""


def build_trainer(config: Config):
    """The vector env (id and spaces checked before TensorFlow loads), then the trainer with its agent."""
    from blocs.envs import make_vector_env

    env = make_vector_env(config.env_id, config.num_envs)
    from agents.trainer import Trainer

    return Trainer(config, env=env)


def train_rows(trainer, epochs: int | None = None) -> list[dict]:
    """Train ``trainer`` in-process without any files (to ``epochs``, default the config's) and close it;
    returns the progress rows."""
    with trainer:
        return trainer.train(epochs)


def progress_columns(trainer) -> tuple:
    """``progress.csv``'s columns: the fixed ones, then the keys of the baseline's metrics, if any."""
    from blocs.logger import PROGRESS_COLUMNS

    metrics = list(trainer.agent.net.metrics) + list(trainer.agent.baseline.fed_metrics)
    return PROGRESS_COLUMNS + tuple(m.key for m in metrics if m.in_row and m.key not in PROGRESS_COLUMNS)


def train_in_folder(trainer, run_dir: str, *, stream=None, progress_bar: bool = True,
                    hparams: dict | None = None, trial_id: str | None = None, checkpoints=None,
                    resumed: bool = False, should_stop=None, command: str | None = None,
                    provenance_extra: dict | None = None) -> RunOutcome:
    """One run of ``trainer`` (an ``agents.trainer.Trainer``) into the existing folder ``run_dir``, to
    ``trainer.config.epochs``, with every file of the contract.

    Writes ``config.json`` (unless ``resumed``: then the folder's files are continued, and the event file is
    a new one whose steps continue), then trains with the console table (on ``stream``), ``progress.csv``,
    the event file and the ``last``/``best`` checkpoints (``checkpoints``: an ``agents.checkpoints.Checkpoints``,
    by default the folder's). ``should_stop`` (polled during training) stops it after the last completed
    epoch, whose ``last`` checkpoint is then saved; Ctrl-C (KeyboardInterrupt) stops it at once, and the
    epochs already checkpointed are kept (all of them with ``checkpoint_every`` 1). ``hparams``
    (name -> bool/int/float/str) adds TensorBoard HParams summaries: the values at the start, the final
    metrics at the end, grouped in the HParams table under ``trial_id`` (unique per run; by default one
    derived from the values). Other exceptions (a NumericsError among them) propagate after the same
    clean-up; the trainer is closed in every case.

    Every call appends one session to the folder's ``run.json`` (:mod:`experiments.provenance`): ``command``
    (default: this process's command line), where and from what code it ran, and how it ended;
    ``provenance_extra`` adds keys to that session.
    """
    from agents.checkpoints import Checkpoints
    from blocs.logger import ConsolePrinter, ProgressCsv, TensorBoardWriter
    from experiments import provenance

    config = trainer.config
    session = provenance.Session(run_dir, command, **(provenance_extra or {}))
    if checkpoints is None:
        checkpoints = Checkpoints(os.path.join(run_dir, CHECKPOINT_DIR), config.checkpoint_every,
                                  config.keep_checkpoints)
    if not resumed:
        write_config(run_dir, config)
    board = TensorBoardWriter(run_dir, graph=None if resumed else trainer.agent.graph,
                              config_markdown=None if resumed else config.markdown_table(),
                              resume_step=trainer.epoch if resumed else None)
    loggers = [ConsolePrinter(config.epochs, first_epoch=trainer.epoch, stream=stream, progress_bar=progress_bar),
               ProgressCsv(os.path.join(run_dir, PROGRESS_FILE), progress_columns(trainer)), board]
    rows: list[dict] = []
    loggers.append(lambda row, summaries=(): rows.append(row))
    earlier: list[dict] = []
    if hparams is not None:
        from experiments import hparams as hp
        board.writer.add_summary(hp.session_start(hparams, trial_id=trial_id))
        if resumed:  # the final metrics are over the whole run, not only this session's epochs
            earlier = progress_numbers(run_dir)[:trainer.epoch]
    interrupted = False
    status = "failure"
    reason = None
    try:
        trainer.train(callbacks=loggers, checkpoints=checkpoints, should_stop=should_stop)
        if trainer.epoch < config.epochs:  # asked to stop: bring 'last' up to the last completed epoch
            interrupted = True
            checkpoints.save_last_if_behind(trainer)
        status = "aborted" if interrupted else "success"
    except KeyboardInterrupt:
        interrupted = True
        status = "aborted"
    except BaseException as exc:
        reason = provenance.one_line(exc)
        raise
    finally:
        session.end({"success": "finished", "aborted": "stopped"}.get(status, "failed"), reason)
        if hparams is not None:
            every = earlier + rows
            for summary in hp.final_metrics(every, interrupted=interrupted):
                board.writer.add_summary(summary, every[-1]["epoch"] if every else 0)
            board.writer.add_summary(hp.session_end(status))
        for logger in loggers:
            if hasattr(logger, "close"):
                logger.close()
        trainer.close()
    return RunOutcome(epochs=trainer.epoch, env_steps=trainer.env_steps, train_seconds=trainer.train_seconds,
                      interrupted=interrupted, rows=tuple(rows))
