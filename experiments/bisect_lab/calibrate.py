"""The measurement that chooses a learning check's settings:
``python -m experiments.bisect_lab.calibrate --check quick`` (on seeds 0-31 unless ``--seeds`` says otherwise).

Each subject (the reference alone, each built-in bug alone, each ``--part`` alone) runs on every seed with
the settings of ``--check`` and the bisect's flags given (``--batch-size``, ``--lr``, ``--epochs``, ``--goal``...),
on the worker pool. For each subject it prints one line: how many seeds pass, the slowest passing seed's epoch
and env steps, the best moving average of the failing seeds, and the mean seconds of a run. A check is right
when the reference and every right part pass on every seed, and every bug and wrong part fails on the check's
own seeds: docs/debugging.md ("How the learning check was chosen") has the measurements made with it.
"""
from __future__ import annotations

import json
import sys
import time

from experiments.bisect_lab.criteria import DEFAULT_CHECK

SUBJECTS_HELP = ("reference, project (the seven project parts together, the bisect's last check), bugs (every "
                 "built-in bug alone), a bug's name, or PART=module:factory (repeatable; default: reference)")


def subjects_from(items: list[str]) -> list[tuple[str, tuple]]:
    """(label, assignment) for every subject named."""
    from agents.reference.injected_bugs import BUGS
    from agents.reference.names import PART_NAMES
    from experiments.bisect_lab.plan import Source

    out: list[tuple[str, tuple]] = []
    for item in items or ["reference"]:
        if item == "reference":
            out.append(("reference", ()))
        elif item == "project":
            out.append(("project parts", tuple((name, Source("project")) for name in PART_NAMES)))
        elif item == "bugs":
            out += [(name, ((bug.part, Source("bug", name)),)) for name, bug in BUGS.items()]
        elif item in BUGS:
            out.append((item, ((BUGS[item].part, Source("bug", item)),)))
        else:
            part, _, spec = item.partition("=")
            out.append((spec, ((part, Source("user", spec)),)))
    return out


def summary(label: str, results: list) -> dict:
    passed = [r for r in results if r.passed]
    failed = [r for r in results if not r.passed]
    slowest = max(passed, key=lambda r: r.env_steps, default=None)
    return {"subject": label, "seeds": len(results), "passed": len(passed),
            "worst_epoch": max((r.epoch for r in passed), default=None),
            "worst_env_steps": slowest.env_steps if slowest else None,
            "failing_seeds": [r.seed for r in failed],
            "best_failing_average": max((r.best_average for r in failed), default=None),
            "mean_seconds": sum(r.seconds for r in results) / len(results),
            "mean_env_steps": sum(r.env_steps for r in results) / len(results),
            "epochs": {r.seed: r.epoch for r in results},
            "returns": {r.seed: r.returns for r in results}, "env_steps": {r.seed: r.env_steps for r in results}}


def line(row: dict) -> str:
    worst = (f"worst pass@{row['worst_epoch']} ({row['worst_env_steps']:,} env steps)"
             if row["worst_epoch"] is not None else "no seed passes")
    fails = (f"; fail on {','.join(map(str, row['failing_seeds']))} (best average "
             f"{row['best_failing_average']:.1f})" if row["failing_seeds"] else "")
    return (f"{row['subject']:<44} {row['passed']:>2}/{row['seeds']:<2} pass  {worst}{fails}; "
            f"a run: {row['mean_env_steps']:,.0f} env steps, {row['mean_seconds']:.2f} s")


def main(argv: list[str] | None = None) -> int:
    from experiments.bisect_lab import engine, flags
    from experiments.runs.workers import WorkerPool

    parser = flags.build_parser()
    parser.prog = "python -m experiments.bisect_lab.calibrate"
    parser.add_argument("--subject", action="append", default=[], help=SUBJECTS_HELP)
    parser.add_argument("--json", metavar="OUT.json", help="append one JSON line per subject to this file")
    parser.set_defaults(seeds=tuple(range(32)))
    args = parser.parse_args(argv)
    with WorkerPool(args.workers or 2) as pool:  # its first worker imports the --part modules (checked_args)
        seeds, settings, _ = flags.checked_args(args, pool)
        check = args.check or (f"--config {args.config}" if args.config else DEFAULT_CHECK)
        print(f"{check}: {settings.criterion.describe()} within {settings.epochs} epochs of {settings.batch_size} "
              f"steps, {settings.num_envs} sub-envs, lr {settings.lr:g}, hidden {settings.hidden_sizes}; "
              f"seeds {seeds[0]}-{seeds[-1]}", flush=True)
        start = time.perf_counter()
        for label, assignment in subjects_from(args.subject):
            tasks = [pool.submit(engine.run_one, assignment, settings, seed) for seed in seeds]
            outcomes = [task.result() for task in tasks]
            errors = [o["error"] for o in outcomes if "error" in o]
            if errors:
                print(f"{label}: error: {errors[0]}", flush=True)
                continue
            row = summary(label, [o["result"] for o in outcomes])
            print(line(row), flush=True)
            if args.json:
                row.update(check=check, batch_size=settings.batch_size, num_envs=settings.num_envs,
                           lr=settings.lr, goal=settings.criterion.goal, window=settings.criterion.window,
                           budget=settings.epochs)
                with open(args.json, "a") as out:
                    out.write(json.dumps(row) + "\n")
    print(f"{time.perf_counter() - start:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
