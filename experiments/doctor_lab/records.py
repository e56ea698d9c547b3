"""What a run left, read for the doctor: its config, its progress rows, how its sessions ended and its target.

Nothing here writes. A run still training is read as far as its complete rows go (a torn last line is left
out); everything else that is not a run's record is refused in one line (:class:`blocs.errors.UsageError`).
"""
from __future__ import annotations

import csv
import dataclasses
import math
import os

import numpy as np

from blocs.criterion import WINDOW
from blocs.errors import UsageError
from experiments.cli.arguments import display_path
from experiments.presets import PRESETS, TARGETS
from experiments.runs import provenance
from experiments.runs.layout import CONFIG_FILE, PROGRESS_FILE, read_config

MIN_EPOCHS = 2
"""A run of fewer epochs has no trend of any kind: it is refused rather than diagnosed."""
NEEDED_COLUMNS = ("epoch", "env_steps", "return_mean", "entropy", "grad_norm")


@dataclasses.dataclass(frozen=True)
class Target:
    """The return a run aims at: the moving average of ``window`` epochs reaching ``threshold``."""

    threshold: float
    window: int
    source: str
    """Where it comes from: ``preset essay-cartpole`` or ``the env's reward_threshold``."""


@dataclasses.dataclass(frozen=True)
class Records:
    run_dir: str
    config: object
    """The run's :class:`blocs.config.Config`."""
    rows: list
    """The complete progress rows, as {column: float}."""
    sessions: list
    """run.json's sessions (empty when the run has none)."""
    target: Target | None

    def column(self, name: str) -> np.ndarray:
        return np.array([row.get(name, math.nan) for row in self.rows], dtype=float)

    @property
    def epochs(self) -> int:
        return len(self.rows)

    @property
    def status(self) -> str:
        """``finished``, ``stopped``, ``failed``, ``running`` (the last session's), or ``unknown``."""
        return str(self.sessions[-1].get("status") or "unknown") if self.sessions else "unknown"

    @property
    def reason(self) -> str:
        return str(self.sessions[-1].get("reason") or "") if self.sessions else ""

    @property
    def shown(self) -> str:
        return display_path(self.run_dir)


def is_run(folder: str) -> bool:
    return os.path.isfile(os.path.join(folder, CONFIG_FILE))


def read_records(run_dir: str) -> Records:
    """The records of ``run_dir``; UsageError (one line) for a folder that is not a run, a damaged or empty
    ``progress.csv`` or a run of fewer than :data:`MIN_EPOCHS` epochs."""
    shown = display_path(run_dir)
    if not os.path.isdir(run_dir):
        raise UsageError(f"{shown!r} is not a folder; pass a run folder such as tb_logs/<experiment>/<run>, or a "
                         f"sweep folder")
    if not is_run(run_dir):
        raise UsageError(f"{shown!r} is not a run folder (it has no {CONFIG_FILE}); pass a folder written by "
                         f"experiments.train or a sweep folder")
    config = read_config(run_dir)
    sessions = provenance.read(run_dir)
    stopped_on_numerics = bool(sessions) and sessions[-1].get("status") == "failed" \
        and "NaN or Inf" in str(sessions[-1].get("reason"))
    rows = read_progress(run_dir, needed=0 if stopped_on_numerics else MIN_EPOCHS)
    return Records(run_dir, config, rows, sessions, find_target(config))


def read_progress(run_dir: str, needed: int = MIN_EPOCHS) -> list[dict]:
    """The complete rows of ``progress.csv``, in epoch order; a torn last line (a run mid-write) left out.
    ``needed`` 0: a run stopped by a NaN/Inf before its first epoch, diagnosed from run.json alone."""
    path = os.path.join(run_dir, PROGRESS_FILE)
    shown = display_path(path)
    if not os.path.isfile(path) and needed == 0:
        return []
    if not os.path.isfile(path):
        raise UsageError(f"{shown} is missing: the run has not finished an epoch yet, nothing to diagnose")
    try:
        with open(path, encoding="utf-8", newline="") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"cannot read {shown} ({exc}); it is not a progress.csv written by experiments.train") \
            from None
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]  # the row being written
    if not lines and needed == 0:
        return []
    if not lines:
        raise UsageError(f"{shown} is empty: the run has not finished an epoch yet, nothing to diagnose")
    header = next(csv.reader([lines[0]]))
    missing = [name for name in NEEDED_COLUMNS if name not in header]
    if missing:
        raise UsageError(f"{shown}: line 1 is not a progress.csv header (no {', '.join(missing)}); the file is "
                         f"damaged")
    rows = []
    for number, fields in enumerate(csv.reader(lines[1:]), start=2):
        row = _row(header, fields)
        if row is None or int(row["epoch"]) != len(rows):
            raise UsageError(f"{shown}: line {number} is not the row of epoch {len(rows)}; the file is damaged")
        rows.append(row)
    if len(rows) < needed:
        raise UsageError(f"{shown} has {len(rows)} epoch(s); the doctor needs at least {MIN_EPOCHS} to see a "
                         f"trend: train longer, then ask again")
    return rows


def _row(header: list, fields: list) -> dict | None:
    if len(fields) != len(header):
        return None
    row = {}
    for name, text in zip(header, fields):
        try:
            row[name] = float(text)
        except ValueError:
            return None
    return row if math.isfinite(row["epoch"]) else None


def find_target(config) -> Target | None:
    """The preset's learning target when the run is a preset's on its own env, else the env's reward
    threshold (the 'solved' return of its spec), else None."""
    preset = PRESETS.get(config.name)
    if config.name in TARGETS and preset is not None and preset.env_id == config.env_id:
        target = TARGETS[config.name]
        return Target(target.threshold, target.window, f"preset {config.name}")
    threshold = env_threshold(config.env_id)
    return None if threshold is None else Target(threshold, WINDOW, f"{config.env_id}'s reward_threshold")


def env_threshold(env_id: str) -> float | None:
    import gymnasium as gym

    from blocs.envs import resolve_env_id

    try:
        spec = gym.spec(resolve_env_id(env_id))
    except Exception:  # an env that cannot be found now: no threshold, the other rules still apply
        return None
    return None if spec.reward_threshold is None else float(spec.reward_threshold)
