"""The runs under a folder, grouped by variant: a sweep's ``<variant>/seed-<s>/`` layout, or runs directly
in the folder as one variant."""
from __future__ import annotations

import json
import os
from collections import Counter
from typing import NamedTuple

import numpy as np

from blocs.commands import python_module
from blocs.errors import UsageError
from experiments.cli.arguments import display_path
from experiments.runs import CONFIG_FILE, PROGRESS_FILE, provenance, read_rows


class Run(NamedTuple):
    variant: str
    seed: int | None
    path: str
    columns: dict
    """column name -> float array, one value per epoch."""
    env_id: str | None


def find_runs(root: str) -> tuple[list[Run], list[str]]:
    """Every run folder under ``root`` with at least one epoch in ``progress.csv``; and the empty ones."""
    if not os.path.isdir(root):
        raise UsageError(f"{root!r} is not a folder; pass a sweep or experiment folder such as tb_logs/NAME")
    runs, empty = [], []
    top = os.path.basename(os.path.abspath(root))
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))  # hidden: a Ray sweep's copy in progress
        if PROGRESS_FILE not in files:
            continue
        columns = read_progress(os.path.join(folder, PROGRESS_FILE))
        if not columns or len(next(iter(columns.values()))) == 0:
            empty.append(folder)
            continue
        parent = os.path.relpath(os.path.dirname(folder), root)
        if os.path.abspath(folder) == os.path.abspath(root):
            parent = "."
        variant = top if parent == "." else parent.replace(os.sep, "/")
        seed, env_id = None, None
        try:
            with open(os.path.join(folder, CONFIG_FILE), encoding="utf-8") as f:
                config = json.load(f)
            seed, env_id = config.get("seed"), config.get("env_id")
        except (OSError, ValueError):
            pass
        runs.append(Run(variant, seed, folder, columns, env_id))
    return runs, empty


def read_progress(path: str) -> dict:
    """column name -> float array of a ``progress.csv``'s numeric columns (those with a number in every row)."""
    rows = read_rows(path)
    if not rows:
        return {}
    return {name: np.array([row[name] for row in rows]) for name in rows[0]
            if all(isinstance(row[name], float) for row in rows)}


def group(runs: list[Run]) -> dict[str, list[Run]]:
    variants: dict[str, list[Run]] = {}
    for run in runs:
        variants.setdefault(run.variant, []).append(run)
    return variants


def check_distinct_seeds(variants: dict[str, list[Run]], root: str) -> None:
    """Refuse a variant whose runs repeat a seed: the same seed gives the same numbers, so counting it twice
    would shrink the band without any evidence (two ``make train`` runs are not two seeds)."""
    for variant, runs in variants.items():
        by_seed: dict[int, list[Run]] = {}
        for run in runs:
            if run.seed is not None:
                by_seed.setdefault(run.seed, []).append(run)
        repeated = {seed: group for seed, group in by_seed.items() if len(group) > 1}
        if repeated:
            seed, same = min(repeated.items())
            where = f"variant {variant!r}" if len(variants) > 1 else display_path(root)
            names = ", ".join(display_path(r.path) for r in same)
            raise UsageError(f"{where}: {len(same)} runs have seed {seed} ({names}); the same seed repeats the same "
                             f"numbers, so it would count as {len(same)} seeds: keep one run per seed under DIR "
                             f"({python_module('experiments.sweep', '--seeds', '0-4')} makes such a folder)")


def ran_on(runs: list[Run]) -> str:
    """Where a variant's runs ran, from their ``run.json`` (last session): ``host (Ray node id) x2; ...``."""

    counts = Counter(provenance.where(provenance.last_session(r.path)) for r in runs)
    return "; ".join(f"{where} x{n}" for where, n in sorted(counts.items()))


def add_ran_on(rows: list[dict], variants: dict[str, list[Run]]) -> None:
    for row in rows:
        row["ran_on"] = ran_on(variants[row["variant"]])
