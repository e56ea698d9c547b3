"""The bisect's seven parts as exercises: ``python -m experiments.bisect --exercise returns=my_returns:returns``.

A solution is checked in two stages, and the report speaks of the exercise, not of the harness:

1. **Contract checks**, on small hand-made inputs whose answers are known: the shapes and
   dtypes of the signature, and what the part must compute (the reward-to-go of ``[1, 0, 2]`` at gamma 0.5
   is ``[1.5, 1, 2]``; the loss's gradient is ``-mask * q / sum(mask)``; the collector records s_t with
   a_t...). The first failed check ends the exercise with what was expected and what came. The solution runs
   in a worker process of its own and the judge in this one (:mod:`experiments.bisect_lab.contract_stage`).
2. **The learning check**: the part alone in the reference (:mod:`agents.reference`), on every seed (0, 1, 2
   by default), must reach the bisect's criterion. The first seed that fails decides; the reference alone then
   runs on the seeds that failed, to tell a part that does not learn from a criterion that cannot be met.

A solution that never returns fails at the limit of the stage it is in (:mod:`experiments.bisect_lab.limits`):
30 s for the contract checks, 20 times the reference's run of the budget for each run of the learning check,
or ``--time-limit`` where it is shorter.

The stubs to start from are ``docs/exercises/<part>.py``; the page ``docs/exercises.md`` lists them, easiest
first, with hints. Solutions are not shipped.
"""
from __future__ import annotations

from typing import Sequence

from experiments.bisect_lab import engine, limits
from experiments.bisect_lab.contract_base import ContractFailure
from experiments.bisect_lab.contract_stage import contract_report
from experiments.bisect_lab.plan import Check, Source
from experiments.bisect_lab.report import Printer, finished_failures

ORDER = ("returns", "batching", "loss", "placeholders", "optimizer", "policy", "collector")
"""The exercises, easiest first (the order of the docs page)."""

EXIT_PASS, EXIT_FAIL, EXIT_REFERENCE_FAILS = 0, 1, 3


class LearningPrinter(Printer):
    """The bisect's progress line of a check, without the bisect's check numbers."""

    def heading(self, index: int, total: int, check: Check) -> str:
        return f"learning: {check.label:<20}"


def run(part: str, spec: str, settings, seeds: Sequence[int], workers: int, stream, pool=None,
        time_limit: float | None = None, contract_pool=None) -> int:
    """The exercise command: contract checks, then the learning check; prints the report, returns the code.
    The contract checks run in ``contract_pool`` (None: a worker of their own), the learning check in ``pool``,
    whose workers not started yet (the command starts one, ``experiments.bisect.EXERCISE_WARM``) start
    (``pool.warm()``) once the contract checks' worker has imported the solution: at most two processes import
    TensorFlow at once on 2 cores, not three. User code past a stage's limit fails the exercise, named."""
    print(f"exercise {part} ({spec})", file=stream, flush=True)
    try:
        report = contract_report(part, spec, time_limit, contract_pool, on_imported=getattr(pool, "warm", None))
    except ContractFailure as exc:
        for name in exc.passed:
            print(f"contract: ok    {name}", file=stream)
        print(f"contract: FAIL: {exc}", file=stream)
        print(f"\nverdict: your {part} does not honour its contract yet; fix what the line above says and run the "
              f"same command again.", file=stream)
        return EXIT_FAIL
    for name in report.passed:
        print(f"contract: ok    {name}", file=stream)
    print(f"learning: your {part} alone in the reference; pass = {settings.criterion.describe()} within "
          f"{settings.epochs} epochs on seeds {','.join(map(str, seeds))}{settings.criterion.describe_floors()}",
          file=stream)
    return _learning(part, spec, settings, seeds, workers, stream, pool,
                     limits.learning_limit(time_limit, settings.epochs, settings.batch_size))


def _learning(part: str, spec: str, settings, seeds: Sequence[int], workers: int, stream, pool,
              time_limit: float | None) -> int:
    """The part alone in the reference on every seed, until one fails; then the reference alone on the seeds
    that failed."""
    check = Check(f"your {part}", (part,), ((part, Source("user", spec)),))
    reference_check = Check("reference alone", (), ())
    try:
        with engine.worker_pool(workers, pool) as workers_pool:
            (result,) = engine.run_checks([check], settings, seeds, workers_pool, stop_at_first_failure=True,
                                          printer=LearningPrinter(stream), workers=workers, time_limit=time_limit)
            if result.passed:
                print(f"\nverdict: PASS. Your {part} honours its contract and the reference learns with it on "
                      f"every seed.", file=stream)
                return EXIT_PASS
            failed = finished_failures(result.results)
            (alone,) = engine.run_checks([reference_check], settings, [r.seed for r in failed], workers_pool,
                                         stop_at_first_failure=True, printer=LearningPrinter(stream),
                                         workers=workers, time_limit=time_limit)
    except engine.BrokenPart as exc:
        print(f"learning: FAIL: {exc}", file=stream)
        return EXIT_FAIL
    if not alone.passed:
        print(f"\nverdict: the reference alone does not meet this criterion either, so it says nothing about your "
              f"{part}: use the default --epochs, --goal and sizes.", file=stream)
        return EXIT_REFERENCE_FAILS
    best = ", ".join(_failure(r) for r in failed)
    print(f"\nverdict: FAIL. Your {part} passes every contract check, but the reference does not learn with it "
          f"({best}; the reference alone passes on {'that seed' if len(failed) == 1 else 'those seeds'}): it "
          f"computes something subtly different. Compare it with the contract in its stub, step by step, on a batch "
          f"of your own.", file=stream)
    return EXIT_FAIL


def _failure(result) -> str:
    """One failing seed for the verdict: its best average, and the floor it stopped at, if one."""
    if result.below is None:
        return f"seed {result.seed}: best average {result.best_average:.1f}"
    return (f"seed {result.seed}: best average {result.best_average:.1f} after {result.below[0]} epochs, below "
            f"{result.below[1]:g}")
