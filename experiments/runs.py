"""Run folders: ``<logdir>/<experiment>/<run>/`` with events, ``config.json``, ``progress.csv``, ``checkpoints/``."""
from __future__ import annotations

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
