"""A run folder's layout: ``<logdir>/<experiment>/<run>/`` with ``config.json``, ``progress.csv``,
``checkpoints/`` and the event files; making the folder, its config file, and checking it can be written."""
from __future__ import annotations

import datetime
import os
import tempfile

from blocs.config import Config
from blocs.errors import ConfigError, UsageError
from agents.files import write_atomic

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
        held = runs_below(run_dir)
        if held:
            more = f" and {len(held) - 3} more" if len(held) > 3 else ""
            raise UsageError(f"{run_dir!r} is not a run folder but holds runs: {', '.join(held[:3])}{more}; pass "
                             f"one of them, such as {os.path.join(run_dir, held[-1])}")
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


def runs_below(folder: str, depth: int = 2) -> list[str]:
    """The run folders (holding a ``config.json``) up to ``depth`` levels below ``folder``, relative to it, in
    name order (the newest of dated runs last): what an experiment or a sweep folder holds."""
    found = []
    try:
        names = sorted(os.listdir(folder))
    except OSError:
        return found
    for name in names:
        path = os.path.join(folder, name)
        if not os.path.isdir(path):
            continue
        if os.path.isfile(os.path.join(path, CONFIG_FILE)):
            found.append(name)
        elif depth > 1:
            found += [os.path.join(name, below) for below in runs_below(path, depth - 1)]
    return found


def check_writable(run_dir: str) -> None:
    """Refuse, before anything is written, a run folder whose files cannot be written (a read-only mount, no
    permission): the folder, its ``checkpoints/`` and ``progress.csv`` are tried for real."""
    path = run_dir
    try:
        for path in (run_dir, os.path.join(run_dir, CHECKPOINT_DIR)):
            if os.path.isdir(path):
                with tempfile.TemporaryFile(dir=path):
                    pass
        path = os.path.join(run_dir, PROGRESS_FILE)
        if os.path.exists(path):
            os.close(os.open(path, os.O_WRONLY | os.O_APPEND))  # opened, nothing written
    except OSError as exc:
        raise UsageError(f"run folder {run_dir!r} cannot be written ({path}: {exc.strerror}); the run cannot "
                         f"continue there: make it writable, or copy the folder and resume the copy") from None
