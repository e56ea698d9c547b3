"""Learning curves over seeds, with a 95% confidence band, and a summary table: ``python -m experiments.plot DIR``.

Every run folder under DIR (a folder holding ``progress.csv``) belongs to the variant named by its parent
folder relative to DIR (a sweep's ``<variant>/seed-<s>/`` layout; runs directly in DIR form one variant
named after DIR). A run folder in a sweep folder whose edited ``sweep.json`` no longer accounts for it is
refused, as ``--resume`` refuses it (:func:`experiments.sweeps.state.check_plotted`).

- The curve of a variant is the mean over its seeds of the metric, on a common x grid. With ``--x epoch``
  the grid is the epochs themselves. With ``--x env_steps`` (each run has its own cumulative step counts)
  it is ``GRID_POINTS`` evenly spaced points from the smallest first x to the largest last x of all runs,
  and each run is linearly interpolated between its own epochs, never extrapolated: outside its own range
  a run does not count, so where seeds stop early the mean is over the seeds that got there, and the
  curve is drawn only where at least half of the variant's seeds are (``MIN_SEED_FRACTION``).
- The band is the 95% Student-t interval of that mean: mean +- t(0.975, n-1) * s / sqrt(n), with s the
  sample standard deviation (ddof 1) of the n seeds present at that x; it needs n >= 2.
- The table, per variant: seeds; the final average (the last ``--window`` epochs of each seed, then mean
  +- the same t half-width over seeds); and the epochs and env steps until the ``--window``-epoch moving
  average first reaches ``--goal`` (median over all seeds, a seed that never reached it counting as later
  than any that did, so the median is "not reached" when half the seeds or more never got there), with
  how many seeds reached it.
"""
from __future__ import annotations

import csv
import json
import math
import os
import sys
from typing import NamedTuple, Sequence

import numpy as np

from blocs.commands import python_module
from blocs.criterion import WINDOW, Criterion
from blocs.errors import UsageError
from blocs.files import write_via_temporary
from experiments import stopping
from experiments.cli import ArgumentParser, display_path
from experiments.confidence import mean_and_ci
from experiments.runs import CONFIG_FILE, PROGRESS_FILE, read_rows
from experiments.sweeps.state import check_plotted

STOPPED = "interrupted; nothing was written"
"""What a stop by signal says."""
PROG = "python -m experiments.plot"
GRID_POINTS = 200
MIN_SEED_FRACTION = 0.5
"""A variant's curve is drawn where at least this fraction of its seeds have data."""
FIGURE_INCHES = (8.0, 5.0)
DPI = 100
"""The PNG is FIGURE_INCHES * DPI pixels: 800 x 500."""


# --- statistics ----------------------------------------------------------------------------------------------
def first_epoch_reaching(values: Sequence[float], goal: float, window: int = WINDOW) -> int | None:
    """Index of the last epoch of the first full ``window`` whose average reaches ``goal``, or None."""
    return Criterion(goal, window).first_epoch(values)


def interpolate(x: np.ndarray, y: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """``y(x)`` linearly interpolated at ``grid``; NaN outside ``[x[0], x[-1]]`` (no extrapolation)."""
    return np.interp(grid, x, y, left=np.nan, right=np.nan)


# --- reading runs --------------------------------------------------------------------------------------------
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


def common_grid(runs: list[Run], x: str) -> np.ndarray:
    if x == "epoch":
        return np.arange(int(min(r.columns[x][0] for r in runs)), int(max(r.columns[x][-1] for r in runs)) + 1,
                         dtype=float)
    return np.linspace(min(r.columns[x][0] for r in runs), max(r.columns[x][-1] for r in runs), GRID_POINTS)


def curves(runs: list[Run], metric: str, x: str, grid: np.ndarray) -> np.ndarray:
    """[seeds, grid] matrix of the metric of each run on the grid (NaN where a run does not reach)."""
    return np.array([interpolate(r.columns[x], r.columns[metric], grid) for r in runs])


# --- summary -------------------------------------------------------------------------------------------------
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
        rows.append(row)
    return rows


def ran_on(runs: list[Run]) -> str:
    """Where a variant's runs ran, from their ``run.json`` (last session): ``host (Ray node id) x2; ...``."""
    from collections import Counter

    from experiments import provenance

    counts = Counter(provenance.where(provenance.last_session(r.path)) for r in runs)
    return "; ".join(f"{where} x{n}" for where, n in sorted(counts.items()))


def add_ran_on(rows: list[dict], variants: dict[str, list[Run]]) -> None:
    for row in rows:
        row["ran_on"] = ran_on(variants[row["variant"]])


def _number(value: float, digits: int = 0) -> str:
    if not math.isfinite(value):
        return "not reached" if value == math.inf else "-"
    return f"{value:,.{digits}f}" if digits else f"{value:,.0f}"


def markdown_table(rows: list[dict], metric: str, goal: float | None, window: int = WINDOW) -> str:
    head = ["variant", "seeds", f"{metric}, last {window} epochs (mean ± 95% CI)"]
    if goal is not None:
        head += [f"epochs to {goal:g} (median)", f"env steps to {goal:g} (median)", "seeds reaching it"]
    where = any("ran_on" in row for row in rows)
    if where:
        head.append("ran on")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        ci = f" ± {row['final_ci95']:.1f}" if math.isfinite(row["final_ci95"]) else ""
        cells = [row["variant"], str(row["seeds"]), f"{row['final_mean']:.1f}{ci}"]
        if goal is not None:
            cells += [_number(row["epochs_to_goal"]), _number(row["env_steps_to_goal"]),
                      f"{row['reached']}/{row['seeds']}"]
        if where:
            cells.append(row.get("ran_on", "?"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_csv(path: str, rows: list[dict], metric: str, goal: float | None, window: int = WINDOW) -> None:
    fields = ["variant", "seeds", "metric", "window", "final_mean", "final_ci95"]
    if goal is not None:
        fields += ["goal", "epochs_to_goal", "env_steps_to_goal", "reached"]
    if any("ran_on" in row for row in rows):
        fields.append("ran_on")
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=fields, lineterminator="\n", extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({**row, "metric": metric, "window": window, "goal": goal})


# --- the figure ----------------------------------------------------------------------------------------------
def draw(path: str, variants: dict[str, list[Run]], metric: str, x: str, goal: float | None, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")  # files only, no display needed
    import matplotlib.pyplot as plt

    all_runs = [r for runs in variants.values() for r in runs]
    grid = common_grid(all_runs, x)
    fig, ax = plt.subplots(figsize=FIGURE_INCHES, dpi=DPI)
    for variant, runs in variants.items():
        mean, half, count = mean_and_ci(curves(runs, metric, x, grid))
        thin = count < max(1, math.ceil(MIN_SEED_FRACTION * len(runs)))
        mean, half = np.where(thin, np.nan, mean), np.where(thin, np.nan, half)
        line, = ax.plot(grid, mean, label=f"{variant} ({len(runs)} seeds)", linewidth=1.5)
        ax.fill_between(grid, mean - half, mean + half, color=line.get_color(), alpha=0.2, linewidth=0)
    if goal is not None:
        ax.axhline(goal, color="grey", linestyle="--", linewidth=1, label=f"goal {goal:g}")
    ax.set_xlabel("env steps" if x == "env_steps" else "epoch")
    ax.set_ylabel(metric)
    ax.set_title(f"{title}: mean over seeds, 95% t-interval band")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


# --- the command ---------------------------------------------------------------------------------------------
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


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Plot learning curves over seeds with a 95% confidence band and "
                                              "write a summary table (markdown and CSV).")
    p.add_argument("dir", metavar="DIR", help="sweep or experiment folder: every progress.csv below it is read")
    p.add_argument("--metric", default="return_mean", metavar="COLUMN",
                   help="progress.csv column to plot (default: return_mean)")
    p.add_argument("--x", default="env_steps", choices=("env_steps", "epoch"), help="x axis (default: env_steps)")
    p.add_argument("--goal", type=float, metavar="Y",
                   help="threshold of the moving average for the to-goal columns (default: the env's solved "
                        "threshold if it has one, e.g. 195 on CartPole-v0)")
    p.add_argument("--window", type=int, default=WINDOW, metavar="N",
                   help=f"epochs of the final and to-goal moving averages (default: {WINDOW})")
    p.add_argument("--out", metavar="FILE.png",
                   help="the figure; the tables go beside it as FILE.md and FILE.csv (default: DIR/METRIC.png)")
    p.add_argument("--where", action="store_true",
                   help="add a column saying where each variant's runs ran (host and Ray node, from run.json)")
    return p


def check_outputs(paths: Sequence[str]) -> None:
    """Refuse outputs that cannot be files: a folder of that name, or a file where a folder must be."""
    for path in paths:
        if os.path.isdir(path):
            raise UsageError(f"--out: {display_path(path)!r} is a folder; give a file name such as "
                             f"{display_path(os.path.join(path, 'curves.png'))}")
        folder = os.path.dirname(os.path.abspath(path))
        while not os.path.exists(folder):
            folder = os.path.dirname(folder)
        if not os.path.isdir(folder):
            raise UsageError(f"--out {display_path(path)!r}: {display_path(folder)!r} is a file, not a folder")


def write_outputs(out: str, writers) -> None:
    """Make ``out``'s folder and write each (path, write(tmp)) whole through a temporary file; a failure (a
    read-only place, a full disk) is one line and leaves no partial file."""
    path = out
    try:
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
        for path, write in writers:
            write_via_temporary(path, write)
    except OSError as exc:
        raise UsageError(f"cannot write {display_path(path)}: {exc.strerror or exc}; nothing partial is left, "
                         f"pass another --out") from None


def _write_text(path: str, text: str) -> None:
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.window < 1:
        raise UsageError(f"invalid --window {args.window}: must be >= 1")
    out = args.out or os.path.join(args.dir, f"{args.metric}.png")
    if not out.lower().endswith(".png"):
        raise UsageError(f"--out {out!r}: the figure is a PNG; give a file name ending in .png")
    check_outputs([out, out[:-4] + ".md", out[:-4] + ".csv"])
    runs, empty = find_runs(args.dir)
    if not runs:
        raise UsageError(f"no run with a non-empty {PROGRESS_FILE} under {args.dir!r}")
    check_plotted(args.dir, [run.path for run in runs])  # no run of a sweep's edited grid mixed in
    numeric = sorted(set.intersection(*(set(r.columns) for r in runs)))
    if args.metric not in numeric:
        raise UsageError(f"--metric {args.metric!r} is not a numeric column of every progress.csv; "
                         f"choose one of {', '.join(numeric)}")
    goal = args.goal if args.goal is not None else default_goal(runs, args.metric)
    variants = group(runs)
    check_distinct_seeds(variants, args.dir)
    rows = summarize(variants, args.metric, goal, args.window)
    if args.where:
        add_ran_on(rows, variants)
    stem = out[:-4]
    table = markdown_table(rows, args.metric, goal, args.window)
    title = os.path.basename(os.path.abspath(args.dir))
    write_outputs(out, [(out, lambda tmp: draw(tmp, variants, args.metric, args.x, goal, title)),
                        (stem + ".md", lambda tmp: _write_text(tmp, table)),
                        (stem + ".csv", lambda tmp: write_csv(tmp, rows, args.metric, goal, args.window))])
    print(table, end="")
    if empty:
        print(f"left out {len(empty)} run(s) without a completed epoch: "
              f"{', '.join(display_path(p) for p in empty)}")
    print(f"wrote {display_path(out)}, {display_path(stem + '.md')}, {display_path(stem + '.csv')}")
    return 0


def entry(argv: list[str] | None = None) -> int:
    """The command, ending in one line when a signal stops it (:mod:`experiments.stopping`)."""
    return stopping.entry(main, argv, PROG, STOPPED)


if __name__ == "__main__":
    sys.exit(entry())
