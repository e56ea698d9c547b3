"""The essay's debugging procedure as a command: ``python -m experiments.bisect``.

1. Turn a working reference into an integration test (:mod:`agents.reference`; check 0 runs it alone).
2. Substitute your parts into it one at a time, re-running the test after each, until it fails: the last
   part inserted is the suspect. ``--one-at-a-time`` tries each part alone in the reference instead.

The parts inserted are the project's (:mod:`agents.reference.project_parts`), a user's (``--part NAME=module:factory``)
or a known-broken one (``--inject BUG``). Every check runs the criterion on every seed, seeds in parallel
processes. Exit code 0: all parts pass; 1: a suspect is named; 2: bad usage, or a part that does not honour
its signature (one that raised, exited, or did not finish within ``--time-limit``); 3: the reference itself
fails (the environment, the budget or the goal is wrong).
"""
from __future__ import annotations

import concurrent.futures as futures
import sys

from experiments.cli import stopping
from experiments.bisect_lab import engine, flags
from experiments.bisect_lab.flags import bug_list, checked_args, planned_workers
from experiments.bisect_lab.plan import candidate_sources, plan_checks
from experiments.bisect_lab.report import EXIT_PASS

PROG = flags.PROG
"""The command's name in its usage line and errors (the console script sets its own)."""
EXERCISE_WARM = 1
"""Workers of the learning check started with an exercise's command (None: all); the others start once the
contract checks' own worker has started and imported the solution. Measured on 2 nearly idle cores
(docs/learners-loop.md): with one started at once, a graph part refused by the learning check came back in
7.5-7.7 s instead of 10.0-10.6 s and a right one in 9.3-9.4 s instead of 10.5-10.6 s, while a graph part's contract
refusal (its worker imports TensorFlow too) stayed at 4.2-4.3 s; with both, that refusal took 6.2-6.4 s (three
processes importing TensorFlow on two cores). A numpy part's stage imports no TensorFlow: one worker more costs
its contract refusal 0.05-0.1 s (0.6 s in all)."""


def build_parser():
    """The bisect's parser (:func:`experiments.bisect_lab.flags.build_parser`), named :data:`PROG`."""
    return flags.build_parser(PROG)


def main(argv: list[str] | None = None, pool: futures.Executor | None = None, cache: dict | None = None) -> int:
    """The command; ``pool`` (worker processes) and ``cache`` (see :func:`experiments.bisect_lab.engine.run_checks`)
    may be shared by callers."""
    args = build_parser().parse_args(argv)
    if args.inject == "list":
        print(bug_list())
        return EXIT_PASS
    # The workers start now, while the flags and the env are checked in this process: a worker's start is paid
    # before the first run is queued, not after (an exercise's: see EXERCISE_WARM). The user's modules are
    # imported in the first worker that is ready, out of reach of this process.
    if args.exercise is not None:
        return _exercise(args, pool)
    with engine.worker_pool(planned_workers(args), pool) as runs:
        seeds, settings, user_parts = checked_args(args, runs)
        workers = planned_workers(args)
        candidates = candidate_sources(user_parts, args.inject)
        plan = plan_checks(args.order, candidates, args.one_at_a_time)
        mode = "each part alone in the reference" if args.one_at_a_time else "parts inserted cumulatively"
        print(f"bisect on {settings.env_id}: {mode}; pass = {settings.criterion.describe()} within "
              f"{settings.epochs} epochs on seeds {','.join(map(str, seeds))}{settings.criterion.describe_floors()}; "
              f"{workers} worker process(es)")
        code, _ = engine.bisect(plan, settings, seeds, workers=workers, one_at_a_time=args.one_at_a_time, pool=runs,
                                cache=cache, time_limit=args.time_limit)  # Ctrl-C: see entry()
    return code


def _exercise(args, pool: futures.Executor | None) -> int:
    """``--exercise``: its contract checks' worker starts at once, beside the checks of the flags here, and so
    do :data:`EXERCISE_WARM` of the learning check's workers; the others start once the solution is imported."""
    from experiments.bisect_lab import contract_stage, exercises

    part, spec = args.exercise
    with contract_stage.stage_worker(part) as contract_pool, \
            engine.worker_pool(planned_workers(args), pool, warm=EXERCISE_WARM) as runs:
        seeds, settings, _ = checked_args(args, runs)
        return exercises.run(part, spec, settings, seeds, planned_workers(args), sys.stdout, pool=runs,
                             time_limit=args.time_limit, contract_pool=contract_pool)


def entry(argv: list[str] | None = None) -> int:
    """The command, with Ctrl-C ending it in one line (exit 130) and its worker processes with it."""
    return stopping.entry(main, argv, PROG, "interrupted; no verdict (the checks finished so far are above)")


if __name__ == "__main__":
    sys.exit(entry())
