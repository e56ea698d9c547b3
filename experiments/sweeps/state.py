"""Where a sweep stands: its ``sweep.json`` (what it was asked to run) and each run folder as ``--resume``
finds it (finished, partial or missing), hence the jobs left to run."""
from __future__ import annotations

import dataclasses
import json
import os
from typing import NamedTuple

from blocs.config import Config
from blocs.errors import UsageError
from experiments.cli import display_path
from experiments.runs import CHECKPOINT_DIR, of_run
from experiments.sweeps.grid import RunSpec, parse_grid

SWEEP_FILE = "sweep.json"


class Job(NamedTuple):
    """One run for a backend to train: start it, or continue it from its last checkpoint (``resume``)."""

    spec: RunSpec
    resume: bool


@dataclasses.dataclass(frozen=True)
class RunState:
    """A run folder of the sweep folder as ``--resume`` finds it."""

    kind: str
    """``finished`` (kept), ``partial`` (continues from its last checkpoint) or ``missing`` (starts)."""
    epochs_done: int = 0
    env_steps: int = 0


def run_state(spec: RunSpec) -> RunState:
    """Finished, partial or missing; a folder without any checkpoint counts as missing (nothing to keep)."""
    checkpoints = os.path.join(spec.run_dir, CHECKPOINT_DIR)
    if not os.path.isdir(spec.run_dir) or not os.path.exists(os.path.join(checkpoints, "last.json")):
        return RunState("missing")
    last = of_run(spec.run_dir, Config.from_dict(spec.config)).latest("last")
    epochs = spec.config["epochs"]
    kind = "finished" if last.epochs_done >= epochs else "partial"
    return RunState(kind, last.epochs_done, last.env_steps)


def read_sweep(root: str) -> dict:
    path = os.path.join(root, SWEEP_FILE)
    if not os.path.isfile(path):
        raise UsageError(f"{display_path(root)!r} has no {SWEEP_FILE}; pass a sweep folder such as tb_logs/<sweep>")
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
        data["base_config"], data["seeds"], data["grid"]  # noqa: B018 - the keys resume needs
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"cannot read {path!r} ({type(exc).__name__}: {exc})") from None
    return data


def recorded_grid(texts: dict) -> list:
    """The grid of a sweep.json (field -> the value texts as given), read again one value at a time."""
    grid = []
    for key, values in texts.items():
        parsed = [parse_grid([f"{key}={text}"])[0] for text in values]
        grid.append((parsed[0][0], [pair for _, pairs in parsed for pair in pairs]))
    return grid


def plan(specs: list[RunSpec]) -> tuple[list[Job], dict[str, RunState]]:
    """What ``--resume`` does with each run: the jobs to run (continue or start) and the finished ones."""
    import shutil

    jobs, kept = [], {}
    for spec in specs:
        state = run_state(spec)
        if state.kind == "finished":
            kept[spec.key] = state
        else:
            if state.kind == "missing" and os.path.isdir(spec.run_dir):
                shutil.rmtree(spec.run_dir)  # no completed epoch was saved: nothing to keep, start again
            jobs.append(Job(spec, state.kind == "partial"))
    return jobs, kept
