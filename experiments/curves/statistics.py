"""The statistics of learning curves over seeds: each run on a common x grid, the mean and its 95% band,
the summary per variant (final average, epochs and env steps to a goal, env steps to solve Gym's way)."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from blocs.criterion import WINDOW, Criterion
from experiments.curves.confidence import mean_and_ci
from experiments.curves.discovery import Run

GRID_POINTS = 200


MIN_SEED_FRACTION = 0.5
"""A variant's curve is drawn where at least this fraction of its seeds have data."""


def first_epoch_reaching(values: Sequence[float], goal: float, window: int = WINDOW) -> int | None:
    """Index of the last epoch of the first full ``window`` whose average reaches ``goal``, or None."""
    return Criterion(goal, window).first_epoch(values)


def interpolate(x: np.ndarray, y: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """``y(x)`` linearly interpolated at ``grid``; NaN outside ``[x[0], x[-1]]`` (no extrapolation)."""
    return np.interp(grid, x, y, left=np.nan, right=np.nan)


def common_grid(runs: list[Run], x: str) -> np.ndarray:
    if x == "epoch":
        return np.arange(int(min(r.columns[x][0] for r in runs)), int(max(r.columns[x][-1] for r in runs)) + 1,
                         dtype=float)
    return np.linspace(min(r.columns[x][0] for r in runs), max(r.columns[x][-1] for r in runs), GRID_POINTS)


def curves(runs: list[Run], metric: str, x: str, grid: np.ndarray) -> np.ndarray:
    """[seeds, grid] matrix of the metric of each run on the grid (NaN where a run does not reach)."""
    return np.array([interpolate(r.columns[x], r.columns[metric], grid) for r in runs])


def summarize(variants: dict[str, list[Run]], metric: str, goal: float | None, window: int = WINDOW) -> list[dict]:
    rows = []
    for variant, runs in variants.items():
        finals = np.array([r.columns[metric][-window:].mean() for r in runs])
        mean, half, _ = mean_and_ci(finals)
        row = {"variant": variant, "seeds": len(runs), "final_mean": float(mean[0]), "final_ci95": float(half[0])}
        if goal is not None:
            reached = [first_epoch_reaching(r.columns[metric], goal, window) for r in runs]
            epochs = np.array([np.inf if e is None else e for e in reached], dtype=float)
            steps = np.array([np.inf if e is None else r.columns["env_steps"][e] for r, e in zip(runs, reached)])
            row.update(epochs_to_goal=float(np.median(epochs)), env_steps_to_goal=float(np.median(steps)),
                       reached=sum(e is not None for e in reached))
        solved = [solved_env_steps(r.columns) for r in runs]
        if all(s is not ... for s in solved):  # every run records Gym's criterion
            row.update(solve_statistics(solved))
        rows.append(row)
    return rows


def solved_env_steps(columns: dict):
    """The env steps at which a run was solved Gym's way (its last ``solved_env_steps``), None if it was not,
    ``...`` for a run written before that column existed."""
    values = columns.get("solved_env_steps")
    if values is None or not len(values):
        return ...
    last = float(values[-1])
    return None if math.isnan(last) else int(last)


def solve_statistics(solved: list) -> dict:
    """Median and max over seeds of the env steps to solve, a seed that never solved counting as later than
    any that did (so the median is infinite when half the seeds or more never solved)."""
    steps = np.array([np.inf if s is None else s for s in solved], dtype=float)
    return {"solved_median": float(np.median(steps)), "solved_max": float(steps.max()),
            "solved": sum(s is not None for s in solved)}


def default_goal(runs: list[Run], metric: str) -> float | None:
    """The env's own solved threshold (CartPole-v0: 195) when every run has the same env and the metric is a return."""
    env_ids = {r.env_id for r in runs}
    if not metric.startswith("return") or len(env_ids) != 1 or None in env_ids:
        return None
    import gymnasium as gym

    try:
        return gym.spec(env_ids.pop().split(":")[-1]).reward_threshold
    except Exception:  # not registered here: no default goal
        return None
