"""Where a sweep stands: its ``sweep.json`` (what it was asked to run) and each run folder as ``--resume``
finds it (finished, partial or missing), hence the jobs left to run; and the edits of ``sweep.json`` that
``--resume`` (and ``experiments.plot``) refuse, because the file no longer describes the runs that exist."""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
from typing import NamedTuple

from blocs.config import Config
from blocs.errors import CheckpointError, UsageError
from experiments.cli.arguments import display_path
from experiments.runs import CHECKPOINT_DIR, of_run, read_config
from experiments.runs.resume import owes_films
from experiments.sweep_lab.grid import RunSpec, parse_grid, run_keys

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
    """Finished, partial or missing; a folder without any checkpoint counts as missing (nothing to keep), and
    one trained to the end that owes the films of recorded episodes as partial (its resume films them)."""
    checkpoints = os.path.join(spec.run_dir, CHECKPOINT_DIR)
    if not os.path.isdir(spec.run_dir) or not os.path.exists(os.path.join(checkpoints, "last.json")):
        return RunState("missing")
    try:
        last = of_run(spec.run_dir, Config.from_dict(spec.config)).latest("last")
    except CheckpointError:  # a damaged index fails this run only, in its own job, as a damaged run.json does
        return RunState("partial")
    epochs = spec.config["epochs"]
    kind = "finished" if last.epochs_done >= epochs else "partial"
    if kind == "finished" and owes_films(spec.run_dir, Config.from_dict(spec.config), last.epochs_done):
        kind = "partial"  # its resume films the recorded episodes whose films were never written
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


def check_unchanged(root: str, specs: list[RunSpec]) -> None:
    """Refuse, before anything is written, a ``sweep.json`` edited since the runs in ``root`` were made: one
    whose grid and seeds no longer account for a run folder, or whose base config differs from the config the
    runs were trained with. A ``sweep.json`` that only adds runs (grid values, seeds) is not refused."""
    check_accounted(root, {spec.key for spec in specs}, run_folders(root), "nothing was changed")
    check_base_config(root, specs)


def run_folders(root: str) -> list[str]:
    """The ``<variant>/<run>`` of every folder two levels under the sweep folder ``root``, sorted (hidden
    ones left out: a Ray sweep's copy in progress)."""
    def folders(path):
        return sorted(name for name in os.listdir(path)
                      if not name.startswith(".") and os.path.isdir(os.path.join(path, name)))

    return [f"{variant}/{run}" for variant in folders(root) for run in folders(os.path.join(root, variant))]


def check_accounted(root: str, keys, folders, done: str) -> None:
    """UsageError naming the run folders (``<variant>/<run>`` under ``root``) that are not among ``keys``, the
    runs of ``root``'s ``sweep.json``; ``done`` says what the refused command did (nothing)."""
    orphans = [folder for folder in folders if folder not in keys]
    if not orphans:
        return
    named = ", ".join(orphans[:3]) + (f" and {len(orphans) - 3} more" if len(orphans) > 3 else "")
    raise UsageError(f"{display_path(os.path.join(root, SWEEP_FILE))}: its grid and seeds no longer account for "
                     f"{len(orphans)} run folder(s) of the sweep ({named}): it was edited after they were made; "
                     f"put its grid and seeds back as they were, or move those folders out of "
                     f"{display_path(root)}; {done}")


def check_base_config(root: str, specs: list[RunSpec]) -> None:
    """UsageError when the config ``sweep.json`` gives a run that exists (it has a checkpoint) differs from the
    one it was trained with, in any field but ``name`` (the sweep folder may be renamed): ``sweep.json``'s base
    config was edited. What a run was trained with is what its last checkpoint records (the fields that decide
    the numbers), and its ``config.json`` for the other fields."""
    differ: dict[str, list] = {}  # field -> [sweep.json's value, the run's, first run, runs]
    for spec in specs:
        trained = _trained_config(spec)
        if trained is None:
            continue
        for key, value in spec.config.items():
            if key != "name" and trained.get(key) != value:
                differ.setdefault(key, [value, trained.get(key), spec.key, 0])[3] += 1
    if differ:
        fields = ", ".join(f"{key} is {json.dumps(mine)} in sweep.json but {json.dumps(theirs)} in {count} run(s) "
                           f"({first}{', ...' if count > 1 else ''})"
                           for key, (mine, theirs, first, count) in differ.items())
        raise UsageError(f"{display_path(os.path.join(root, SWEEP_FILE))}: its base config differs from the config "
                         f"the sweep's runs were trained with: {fields}; sweep.json was edited after the runs "
                         f"started, so nothing was resumed or changed: put sweep.json back as it was, or start a "
                         f"new sweep")


def _trained_config(spec: RunSpec) -> dict | None:
    """The config the run was trained with: its ``config.json``, whose fields its last checkpoint records agree
    with it; None when the run has no checkpoint (it starts again), or either cannot be read or they disagree (a
    damaged run file fails that run alone, in its own job, whose resume says why)."""
    if not os.path.exists(os.path.join(spec.run_dir, CHECKPOINT_DIR, "last.json")):
        return None
    try:
        ran, last = read_config(spec.run_dir).to_dict(), of_run(spec.run_dir).latest("last")
    except UsageError:
        return None
    if last is None or any(ran.get(key) != value for key, value in (last.config or {}).items()):
        return None
    return ran


def sweep_run_keys(root: str) -> set[str] | None:
    """The ``<variant>/seed-<s>`` of every run of the sweep folder ``root``'s ``sweep.json``; None when ``root``
    has none, or it cannot be read."""
    try:
        data = read_sweep(root)
        return set(run_keys(recorded_grid(data["grid"]), data["seeds"]))
    except (UsageError, AttributeError, TypeError):
        return None


def check_plotted(root: str, run_dirs) -> None:
    """UsageError when a run folder under ``root`` lies in a sweep folder (its nearest folder, ``root`` or below,
    with a ``sweep.json``) whose grid and seeds do not account for it: ``--resume``'s rule, so that a plot
    never mixes runs of an edited grid into the sweep's. A ``sweep.json`` that cannot be read checks nothing."""
    top = os.path.abspath(root)
    in_sweep: dict[str, list[str]] = {}
    for run_dir in run_dirs:
        relative = os.path.relpath(os.path.abspath(run_dir), top)
        parts = [] if relative == os.curdir else relative.split(os.sep)  # a run in DIR itself is in no sweep
        for depth in range(len(parts) - 1, -1, -1):
            folder = os.path.join(top, *parts[:depth])
            if os.path.isfile(os.path.join(folder, SWEEP_FILE)):
                in_sweep.setdefault(folder, []).append("/".join(parts[depth:]))
                break
    for folder, runs in sorted(in_sweep.items()):
        keys = sweep_run_keys(folder)
        if keys is not None:
            check_accounted(folder, keys, sorted(runs), "nothing was written")
