"""Many seeds, many settings: ``python -m experiments.sweep --config essay-cartpole --seeds 0-9``.

The preset (with any config flag applied to every run), times the ``--grid`` values, times the seeds, gives
the runs (:mod:`experiments.sweep_lab.grid`). Each is a normal training run with its own run folder
``<logdir>/<sweep>/<variant>/seed-<s>/``, so TensorBoard and ``experiments.plot`` compare them directly.
A backend trains them (:mod:`experiments.sweep_lab.backends`): ``--backend local`` (default) on this machine's
worker pool, ``--backend ray`` as Ray Tune trials. ``--resume SWEEP_DIR`` continues an interrupted sweep:
finished runs are kept, stopped ones continue from their last checkpoint, missing ones start
(:mod:`experiments.sweep_lab.state`).
"""
from __future__ import annotations

import datetime
import json
import os
import sys
import time

from blocs.commands import path_argument, python_module
from blocs.config import Config
from blocs.errors import UsageError
from experiments import runs
from experiments.cli import stopping
from experiments.cli.arguments import (ArgumentParser, add_config_arguments, config_from_args, display_path,
                                       folder_name, folder_path)
from experiments.runs import RunLock
from experiments.sweep_lab.backends import BACKENDS
from experiments.sweep_lab.display import Progress, clock
from experiments.sweep_lab.grid import NOT_IN_GRID, RunSpec, check_run_count, expand, parse_grid, parse_seeds
from experiments.sweep_lab.job import CONSOLE_FILE
from experiments.sweep_lab.state import SWEEP_FILE, Job, check_unchanged, plan, read_sweep, recorded_grid

PROG = "python -m experiments.sweep"
STOPPED = "stopped by {signal} before any run started"
RESUME_FLAGS = ("backend", "workers", *(flag for backend in BACKENDS.values() for flag in backend.flags))
"""The flags ``--resume`` takes (where and how to run); everything else comes from the sweep's sweep.json."""


def _flag_list(dests) -> str:
    flags = [f"--{dest.replace('_', '-')}" for dest in dests]
    return ", ".join(flags[:-1]) + f" and {flags[-1]}" if len(flags) > 1 else flags[0]


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Run a preset over many seeds and a grid of settings, locally "
                                              "or on Ray; each run gets its own run folder.")
    add_config_arguments(p, exclude=NOT_IN_GRID)
    p.add_argument("--seeds", default="0-4", metavar="0-9", help="seeds to run, e.g. 0-9 or 0,3,5-7 (default 0-4)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                   help="a config field and its values (repeat for more fields; every combination runs); "
                        "values as their flags read them; a list field's values separated by ';' "
                        "(hidden_sizes='32;64,64'), booleans as true,false")
    p.add_argument("--name", type=folder_name, metavar="SWEEP",
                   help="sweep folder under --logdir (default: preset name, date and time); never reused")
    p.add_argument("--logdir", default="tb_logs", type=folder_path, metavar="DIR", help="log root (default: tb_logs)")
    p.add_argument("--backend", choices=tuple(BACKENDS), default=None,
                   help="; ".join(f"{name}: {backend.help}" for name, backend in BACKENDS.items()))
    p.add_argument("--workers", type=int, metavar="N",
                   help="runs at once (default: the core count; with ray, the cluster's CPUs)")
    for backend in BACKENDS.values():
        backend.add_arguments(p)
    p.add_argument("--resume", metavar="SWEEP_DIR",
                   help="continue an interrupted sweep: finished runs are kept, stopped ones continue from "
                        f"their last checkpoint, missing ones start; only {_flag_list(RESUME_FLAGS)} may be "
                        f"given with it")
    return p


def resume_command(shown: str) -> str:
    return python_module("experiments.sweep", "--resume", shown)


def check_resume_flags(parser: ArgumentParser, args) -> None:
    given = parser.given_flags(args, allowed=("resume", *RESUME_FLAGS))
    if given:
        raise UsageError(f"--resume continues a sweep with its own sweep.json; only {_flag_list(RESUME_FLAGS)} "
                         f"may be given with it, not {', '.join(given)}")


def check_backend_flags(args, backend: str) -> None:
    """A backend's own flags go with that backend only."""
    for other in BACKENDS.values():
        for dest in other.flags if other.name != backend else ():
            if getattr(args, dest, None):
                raise UsageError(f"--{dest.replace('_', '-')} needs --backend {other.name}")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"invalid --workers {args.workers}: must be >= 1")
    if args.resume is not None:
        check_resume_flags(parser, args)
        root = os.path.abspath(args.resume.rstrip("/") or args.resume)
        recorded = read_sweep(root)
        name, grid, seeds = os.path.basename(root), recorded_grid(recorded["grid"]), tuple(recorded["seeds"])
        base, command = Config.from_dict(recorded["base_config"]), recorded.get("command", "")
        backend_name = args.backend or recorded.get("backend", next(iter(BACKENDS)))
    else:
        base, seeds, grid = config_from_args(args), parse_seeds(args.seeds), parse_grid(args.grid)
        name = args.name or f"{args.config}-{datetime.datetime.now().strftime('%Y%m%d-%H%M%S')}"
        root = os.path.abspath(os.path.join(args.logdir, name))
        from experiments.runs.provenance import command_line
        command = command_line() if argv is None else " ".join(["python -m experiments.sweep", *argv])
        backend_name = args.backend or next(iter(BACKENDS))
    check_backend_flags(args, backend_name)
    backend = BACKENDS[backend_name](args)  # its own checks, before anything is written
    check_run_count(seeds, grid)
    specs = expand(base, grid, seeds, root, name, command)  # every config validated before anything is written
    check_envs(specs)
    if args.resume is None and os.path.exists(root):
        raise UsageError(f"sweep folder {display_path(root)} exists already; choose another --name")
    workers = args.workers or backend.default_workers()
    # One driver per sweep: a second --resume (or one while the sweep runs) is refused whole, before any write.
    lock = RunLock(root, what="sweep folder") if args.resume is not None else None
    try:
        if args.resume is not None:
            check_unchanged(root, specs)  # a sweep.json edited since its runs were made, before any write
        backend.start(workers)  # a bad address stops here, before any write
        try:
            return run_sweep(args, backend, specs, root, seeds, grid, workers)
        finally:
            backend.close()
    finally:
        if lock is not None:
            lock.release()


def check_envs(specs) -> None:
    """Make each distinct env of the sweep once, as training will (id, import, spaces), and where its runs
    record (``--record-every``, ``--render-training``) start its renderer as training will: UsageError first,
    before the sweep folder exists, rather than every run failing alike."""
    for env_id in dict.fromkeys(spec.config["env_id"] for spec in specs):
        runs.check_env(env_id)
    recording = {}
    for spec in specs:
        if spec.config.get("record_every", 0) > 0:
            key = (spec.config["env_id"], bool(spec.config.get("render_training")))
            recording.setdefault(key, Config.from_dict(spec.config))
    for config in recording.values():
        watcher = runs.start_watcher(config)
        try:
            watcher.wait_ready()  # an env that cannot render, no display for a window: one line now
        finally:
            watcher.close()


def run_sweep(args, backend, specs, root, seeds, grid, workers) -> int:
    shown = display_path(root)
    if args.resume is None:
        write_sweep_file(args, specs, root, seeds, grid, backend.name, workers)
        lock = RunLock(root, what="sweep folder")  # while it runs, a --resume of it is refused
        jobs, kept = [Job(spec, False) for spec in specs], {}
    else:
        lock, (jobs, kept) = None, plan(specs)
    where = backend.where(workers)
    if args.resume is None:
        print(f"sweep folder: {shown}: {len(specs)} runs ({len(specs) // len(seeds)} variant(s) x {len(seeds)} "
              f"seed(s)) on {where}; each run's console is in its {CONSOLE_FILE}", flush=True)
    else:
        continuing = sum(job.resume for job in jobs)
        print(f"sweep folder: {shown} resumed: {len(kept)} finished run(s) kept, {continuing} continue from their "
              f"last checkpoint, {len(jobs) - continuing} start; on {where}", flush=True)
    progress = Progress(len(specs))
    for key, state in kept.items():
        progress.kept(key, state)
    try:
        complete = backend.run(jobs, workers, progress) if jobs else True
    finally:
        progress.close()
        if lock is not None:
            lock.release()
    return report(specs, progress, complete, shown, workers)


def write_sweep_file(args, specs, root, seeds, grid, backend: str, workers) -> None:
    """The new sweep folder and its ``sweep.json``: what ``--resume`` reads back."""
    try:
        os.makedirs(root)
    except OSError as exc:
        raise UsageError(f"cannot create sweep folder {root!r}: {exc.strerror}; pass a writable --logdir") from None
    base = Config.from_dict(specs[0].config)
    with open(os.path.join(root, SWEEP_FILE), "w", encoding="utf-8") as f:
        json.dump({"preset": args.config, "base_config": config_from_args(args).replace(name=base.name).to_dict(),
                   "seeds": list(seeds), "grid": {key: [text for text, _ in values] for key, values in grid},
                   "variants": sorted({s.variant for s in specs}, key=[s.variant for s in specs].index),
                   "backend": backend, "workers": workers, "command": specs[0].command}, f, indent=2)
        f.write("\n")


def report(specs: list[RunSpec], progress: Progress, complete: bool, shown: str, workers: int | None = None) -> int:
    results = progress.results
    failed = [results[s.key] for s in specs if s.key in results and results[s.key]["status"] == "failed"]
    interrupted = [s.key for s in specs if s.key in results and results[s.key]["status"] == "interrupted"]
    stopped = [s.key for s in specs if s.key not in results and s.key in progress.running]
    missing = [s.key for s in specs if s.key not in results and s.key not in progress.running]
    print(f"sweep finished: {progress.status().split(';')[0]}; {_time_spent(progress, workers)}")
    if interrupted or stopped:
        print(f"interrupted ({len(interrupted) + len(stopped)}), completed epochs kept: "
              f"{', '.join(interrupted + stopped)}")
    if missing:
        print(f"not started ({len(missing)}): {', '.join(missing)}")
    for result in failed:
        print(f"FAILED {result['key']}: {result['error']}", file=sys.stderr)
    finished = [results[s.key] for s in specs if s.key in results and results[s.key]["status"] != "failed"]
    if finished:
        from experiments.doctor_lab.marks import top_findings
        from experiments.sweep_lab.display import final_table

        marks = top_findings({s.key: s.run_dir for s in specs if s.key in results})
        print("\n".join(final_table(finished, marks)))
        if any(marks.values()):
            print(f"runs marked ! have a doctor's finding: {python_module('experiments.doctor', path_argument(shown))}")

    if len(failed) < len(results):
        from experiments.train import tensorboard_command

        print(f"look at it: {python_module('experiments.plot', path_argument(shown))}")
        print(f"            {tensorboard_command(shown)}")
    if not complete or interrupted or stopped or missing:
        print(f"stopped: {len(results) - len(failed)} of {len(specs)} runs finished; resume with: "
              f"{resume_command(path_argument(shown))}", file=sys.stderr)
        return stopping.STOP_EXIT.get(progress.stopped_by, 130)  # 143 for SIGTERM
    if any(result.get("lost") for result in failed):
        print(f"runs lost with their node or worker continue with: {resume_command(path_argument(shown))}",
              file=sys.stderr)
    return 1 if failed else 0


def entry(argv: list[str] | None = None) -> int:
    """The command, ending in one line when a signal stops it before any run started (once runs train, the
    backend stops them and reports)."""
    return stopping.entry(main, argv, PROG, STOPPED)


def _time_spent(progress: Progress, workers: int | None) -> str:
    """Elapsed time, and how much of the workers' time went into training: the runs' training seconds
    (those trained by this invocation) / workers / elapsed."""
    elapsed = time.monotonic() - progress.start
    text = f"{clock(elapsed)} elapsed"
    trained = sum(result.get("train_seconds") or 0.0 for result in progress.results.values())
    if trained and workers and elapsed > 0:
        text += f", {trained:.1f} s of training on {workers} worker(s) (efficiency {trained / workers / elapsed:.2f})"
    return text


if __name__ == "__main__":
    # Run the imported module's main, so that what is sent to other processes is experiments.sweep's
    # (importable there), not this __main__'s.
    from experiments import sweep

    sys.exit(sweep.entry())
