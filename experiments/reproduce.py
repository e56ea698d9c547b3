"""Reproduce every preset's learning target: ``python -m experiments.reproduce`` (or ``make reproduce``).

Trains each preset on several seeds on the worker pool (``--jobs`` runs at a time, as a local sweep trains its
runs), then writes ``<out>/results.md`` (preset, seeds, env steps, final 5-epoch moving average of the batch
mean return, mean +- std over seeds, target reached, wall-clock) and one learning-curve PNG per preset under
``<out>/curves/``. The runs stay in ``<logdir>/<preset>/seed-<s>/`` as ordinary run folders. Run it again
with the same ``--logdir`` and it goes on where it stopped: finished runs are kept, stopped ones continue
from their last checkpoint, missing ones start.
"""
from __future__ import annotations

import os
import sys

from blocs.errors import SignalInterrupt, UsageError
from experiments.cli import stopping
from experiments.cli.arguments import ArgumentParser, display_path
from experiments.curves.results import machine_description, plot_curves, results_markdown, summarize
from experiments.presets import PRESETS, TARGETS
from experiments.runs import read_rows
from experiments.runs.hparams import config_hparams
from experiments.sweep_lab.backends.local import LocalBackend
from experiments.sweep_lab.display import Progress
from experiments.sweep_lab.grid import RunSpec, parse_seeds
from experiments.sweep_lab.state import plan

STOPPED = "stopped by {signal}; the completed epochs are kept: the same command continues"
"""What a stop by signal says."""
PROG = "python -m experiments.reproduce"
DEFAULT_SEEDS = (0, 1, 2)


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Train every preset on several seeds; write a results table "
                                              "and learning curves.")
    p.add_argument("preset", nargs="*", metavar="PRESET",
                   help="presets to reproduce, as --presets names them (the page is then results-<PRESET>.md)")
    p.add_argument("--presets", default=None, metavar="A,B",
                   help=f"comma-separated presets (default: all: {','.join(PRESETS)})")
    p.add_argument("--seeds", default=",".join(map(str, DEFAULT_SEEDS)), metavar="0-9",
                   help="seeds of each preset, such as 0,1,2 or 0-9 (default: 0,1,2)")
    p.add_argument("--page", metavar="NAME",
                   help="the results page's name, written as <out>/NAME.md (default: results for --presets, "
                        "results-<PRESET>[+<PRESET>...] for presets named as arguments)")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="runs at a time, one worker process each (default: 1; wall-clock numbers are cleanest at 1)")
    p.add_argument("--epochs", type=int, metavar="N",
                   help="override every preset's epochs, for a quick look (the targets need the preset's own)")
    p.add_argument("--logdir", default=os.path.join("tb_logs", "reproduce"), metavar="DIR",
                   help="log root of the runs (default: tb_logs/reproduce)")
    p.add_argument("--out", default="docs", metavar="DIR",
                   help="where results.md and curves/ are written (default: docs)")
    return p


def parse_presets(text: str) -> list[str]:
    names = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in names if name not in PRESETS]
    if not names or unknown:
        raise UsageError(f"unknown preset(s) {', '.join(unknown) or '(none given)'}; "
                         f"choose from {', '.join(PRESETS)}")
    untargeted = [name for name in names if name not in TARGETS]
    if untargeted:
        raise UsageError(f"preset(s) {', '.join(untargeted)} have no learning target in experiments.presets.TARGETS")
    return names


def run_specs(presets: list[str], seeds, logdir: str, epochs: int | None) -> list:
    """One run per preset and seed, in ``<logdir>/<preset>/seed-<s>/`` (every config validated)."""
    specs = []
    for preset in presets:
        for seed in seeds:
            config = PRESETS[preset].replace(seed=seed, **({} if epochs is None else {"epochs": epochs}))
            specs.append(RunSpec(root=os.path.abspath(logdir), variant=preset, seed=seed, config=config.to_dict(),
                                 hparams={"variant": preset, **config_hparams(config)}))
    return specs


def train_all(specs: list, jobs: int) -> dict:
    """Train what is left of ``specs`` on the worker pool; {key: result}. UsageError naming the first run
    that failed; KeyboardInterrupt (their completed epochs kept) when stopped."""
    todo, kept = plan(specs)
    progress = Progress(len(specs))
    for key, state in kept.items():
        progress.kept(key, state)
    try:
        complete = LocalBackend(None).run(todo, jobs, progress) if todo else True
    finally:
        progress.close()
    failed = [result for result in progress.results.values() if result["status"] == "failed"]
    if failed:
        raise UsageError(f"training {failed[0]['key']} failed: {failed[0]['error']}")
    if not complete or any(result["status"] != "done" for result in progress.results.values()):
        raise SignalInterrupt  # runs stopped by Ctrl-C: a stop, as the signal's own
    return progress.results


def finished_run(spec, result: dict) -> dict:
    """A trained run as the summary reads it: its progress rows, and its wall-clock when trained now."""
    return {"preset": spec.variant, "seed": spec.seed, "run_dir": spec.run_dir, "rows": read_rows(spec.run_dir),
            "wall": result.get("wall_seconds")}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.preset and args.presets is not None:
        raise UsageError("name the presets either as arguments or with --presets, not both")
    presets = parse_presets(",".join(args.preset) if args.preset else args.presets or ",".join(PRESETS))
    args.seeds = parse_seeds(args.seeds)
    page = args.page or ("results-" + "+".join(presets) if args.preset else "results")
    if not page or "/" in page or page.startswith("."):
        raise UsageError(f"--page {page!r}: expected a file name without '/', such as results-fast")
    if args.epochs is not None and args.epochs < 1:
        raise UsageError(f"--epochs must be >= 1, got {args.epochs}")
    if args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
    for flag, path in (("--out", args.out), ("--logdir", args.logdir)):  # before any run trains
        if os.path.exists(path) and not os.path.isdir(path):
            raise UsageError(f"{flag} {path!r} is a file, not a folder; pass a folder")
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        from blocs.commands import pip_install

        raise UsageError(f"the learning curves need matplotlib: {pip_install('matplotlib')}") from None
    specs = run_specs(presets, args.seeds, args.logdir, args.epochs)
    print(f"{len(specs)} runs ({len(presets)} presets x {len(args.seeds)} seeds), {args.jobs} at a time, "
          f"logs in {args.logdir}", flush=True)
    try:
        results = train_all(specs, args.jobs)
    except KeyboardInterrupt:
        print(f"stopped: the completed epochs are kept; {PROG} with the same flags continues", file=sys.stderr)
        return 130
    done = {(spec.variant, spec.seed): finished_run(spec, results[spec.key]) for spec in specs}
    curves = os.path.join(args.out, "curves")
    os.makedirs(curves, exist_ok=True)
    summaries = []
    for preset in presets:
        runs = [done[(preset, seed)] for seed in args.seeds]
        summaries.append(summarize(preset, runs))
        plot_curves(preset, runs, os.path.join(curves, f"{preset}.png"))
    given = sys.argv[1:] if argv is None else list(argv)
    command = " ".join([PROG, *given])
    path = os.path.join(args.out, page + ".md")
    with open(path, "w", encoding="utf-8") as f:
        f.write(results_markdown(summaries, machine_description(), command, args.jobs))
    print(f"wrote {display_path(path)} and {len(presets)} curve(s) in {display_path(curves)}")
    return 0


def entry(argv: list[str] | None = None) -> int:
    """The command, ending in one line when a signal stops it (:mod:`experiments.cli.stopping`)."""
    return stopping.entry(main, argv, PROG, STOPPED)


if __name__ == "__main__":
    sys.exit(entry())
