"""Learning curves over seeds, with a 95% confidence band, and a summary table: ``python -m experiments.plot DIR``.

Every run folder under DIR (a folder holding ``progress.csv``) belongs to the variant named by its parent
folder relative to DIR (a sweep's ``<variant>/seed-<s>/`` layout; runs directly in DIR form one variant
named after DIR). A run folder in a sweep folder whose edited ``sweep.json`` no longer accounts for it is
refused, as ``--resume`` refuses it (:func:`experiments.sweep_lab.state.check_plotted`).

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

import os
import sys
from typing import Sequence


from blocs.criterion import WINDOW
from blocs.errors import UsageError
from agents.files import write_via_temporary
from experiments.cli import stopping
from experiments.cli.arguments import ArgumentParser, display_path
from experiments.runs import PROGRESS_FILE
from experiments.sweep_lab.state import check_plotted
from experiments.curves.discovery import add_ran_on, check_distinct_seeds, find_runs, group
from experiments.curves.drawing import draw, draw_solve, markdown_table, write_csv
from experiments.curves.statistics import default_goal, summarize

STOPPED = "interrupted; nothing was written"
"""What a stop by signal says."""
PROG = "python -m experiments.plot"


# --- statistics ----------------------------------------------------------------------------------------------


# --- reading runs --------------------------------------------------------------------------------------------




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
                   help="the figure; the tables go beside it as FILE.md and FILE.csv, and, when the runs record "
                        "Gym's criterion, the env steps to solve of each variant as FILE-solve.png "
                        "(default: DIR/METRIC.png)")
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
    stem = out[:-4]
    check_outputs([out, stem + ".md", stem + ".csv", stem + "-solve.png"])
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
    table = markdown_table(rows, args.metric, goal, args.window)
    title = os.path.basename(os.path.abspath(args.dir))
    writers = [(out, lambda tmp: draw(tmp, variants, args.metric, args.x, goal, title)),
               (stem + ".md", lambda tmp: _write_text(tmp, table)),
               (stem + ".csv", lambda tmp: write_csv(tmp, rows, args.metric, goal, args.window))]
    solve = all("solved_median" in row for row in rows)
    if solve:
        writers.append((stem + "-solve.png", lambda tmp: draw_solve(tmp, variants, title)))
    write_outputs(out, writers)
    print(table, end="")
    if empty:
        print(f"left out {len(empty)} run(s) without a completed epoch: "
              f"{', '.join(display_path(p) for p in empty)}")
    also = f", {display_path(stem + '-solve.png')}" if solve else ""
    print(f"wrote {display_path(out)}, {display_path(stem + '.md')}, {display_path(stem + '.csv')}{also}")
    return 0


def entry(argv: list[str] | None = None) -> int:
    """The command, ending in one line when a signal stops it (:mod:`experiments.cli.stopping`)."""
    return stopping.entry(main, argv, PROG, STOPPED)


if __name__ == "__main__":
    sys.exit(entry())
