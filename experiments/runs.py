"""Run folders: ``<logdir>/<experiment>/<run>/`` with events, ``config.json``, ``progress.csv``, ``checkpoints/``."""
from __future__ import annotations

import dataclasses
import datetime
import os

from blocs.config import Config
from blocs.errors import UsageError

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
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(config.to_json())
    os.replace(tmp, path)
    return path


def read_config(run_dir: str) -> Config:
    path = os.path.join(run_dir, CONFIG_FILE)
    if not os.path.isdir(run_dir):
        raise UsageError(f"run folder {run_dir!r} does not exist")
    if not os.path.isfile(path):
        raise UsageError(f"{run_dir!r} has no {CONFIG_FILE}; pass a run folder written by experiments.train")
    with open(path, encoding="utf-8") as f:
        return Config.from_json(f.read())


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


def build_agent(config: Config):
    """The vector env (id and spaces checked before TensorFlow loads), then the agent with its graph."""
    from blocs.envs import make_vector_env

    env = make_vector_env(config.env_id, config.num_envs)
    from agents import ReinforceAgent

    return ReinforceAgent(config, env=env)


def train_in_folder(agent, run_dir: str, *, stream=None, progress_bar: bool = True,
                    hparams: dict | None = None, trial_id: str | None = None) -> RunOutcome:
    """One complete run of ``agent`` into the existing folder ``run_dir``, with every file of the contract.

    Writes ``config.json``, then trains with the console table (on ``stream``), ``progress.csv`` and the
    event file; Ctrl-C stops it after the epoch in progress is dropped, and the completed epochs are kept.
    The checkpoint of the last completed epoch is saved and the agent closed in every case. ``hparams``
    (name -> bool/int/float/str) adds TensorBoard HParams summaries: the values at the start, the final
    metrics at the end, grouped in the HParams table under ``trial_id`` (unique per run; by default one
    derived from the values). Other exceptions propagate after the same clean-up.
    """
    from blocs.logger import ConsolePrinter, ProgressCsv, TensorBoardWriter

    config = agent.config
    write_config(run_dir, config)
    board = TensorBoardWriter(run_dir, graph=agent.graph, config_markdown=config.markdown_table())
    loggers = [ConsolePrinter(config.epochs, stream=stream, progress_bar=progress_bar),
               ProgressCsv(os.path.join(run_dir, PROGRESS_FILE)), board]
    rows: list[dict] = []
    loggers.append(lambda row, summaries=(): rows.append(row))
    if hparams is not None:
        from experiments import hparams as hp
        board.writer.add_summary(hp.session_start(hparams, trial_id=trial_id))
    interrupted = False
    status = "failure"
    try:
        agent.train(callbacks=loggers)
        status = "success"
    except KeyboardInterrupt:
        interrupted = True
        status = "aborted"
    finally:
        if hparams is not None:
            for summary in hp.final_metrics(rows):
                board.writer.add_summary(summary, rows[-1]["epoch"] if rows else 0)
            board.writer.add_summary(hp.session_end(status))
        for logger in loggers:
            if hasattr(logger, "close"):
                logger.close()
        agent.save(os.path.join(run_dir, CHECKPOINT_DIR, "last"))
        agent.close()
    return RunOutcome(epochs=agent.epoch, env_steps=agent.env_steps, train_seconds=agent.train_seconds,
                      interrupted=interrupted, rows=tuple(rows))
