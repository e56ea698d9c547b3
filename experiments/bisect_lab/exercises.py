"""The bisect's seven parts as exercises: ``python -m experiments.bisect --exercise returns=my_returns:returns``.

A solution is checked in two stages, and the report speaks of the exercise, not of the harness:

1. **Contract checks**, in this process, on small hand-made inputs whose answers are known: the shapes and
   dtypes of the signature, and what the part must compute (the reward-to-go of ``[1, 0, 2]`` at gamma 0.5
   is ``[1.5, 1, 2]``; the loss's gradient is ``-mask * q / sum(mask)``; the collector records s_t with
   a_t...). The first failed check ends the exercise with what was expected and what came.
2. **The learning check**: the part alone in the reference (:mod:`agents.reference`), on every seed (0, 1, 2
   by default), must reach the bisect's criterion. If it does not, the reference alone runs on the same
   seeds, to tell a part that does not learn from a criterion that cannot be met.

A solution that never returns fails at the time limit (``--time-limit``, :mod:`experiments.bisect_lab.limits`),
in either stage.

The stubs to start from are ``docs/exercises/<part>.py``; the page ``docs/exercises.md`` lists them, easiest
first, with hints. Solutions are not shipped.
"""
from __future__ import annotations

from typing import Sequence

from experiments.bisect_lab import engine, limits
from experiments.bisect_lab.contract_base import ContractFailure
from experiments.bisect_lab.contracts import check_contract
from experiments.bisect_lab.plan import Check, Source
from experiments.bisect_lab.report import Printer

ORDER = ("returns", "batching", "loss", "placeholders", "optimizer", "policy", "collector")
"""The exercises, easiest first (the order of the docs page)."""

EXIT_PASS, EXIT_FAIL, EXIT_REFERENCE_FAILS = 0, 1, 3


class LearningPrinter(Printer):
    """The bisect's progress line of a check, without the bisect's check numbers."""

    def heading(self, index: int, total: int, check: Check) -> str:
        return f"learning: {check.label:<20}"


def run(part: str, spec: str, settings, seeds: Sequence[int], workers: int, stream, pool=None,
        time_limit: float | None = None) -> int:
    """The exercise command: contract checks, then the learning check; prints the report, returns the code.
    User code past ``time_limit`` seconds (in either stage) fails the exercise, named."""
    fn = engine.load_factory(spec, time_limit)
    print(f"exercise {part} ({spec})", file=stream)
    try:
        with limits.within(time_limit):
            report = check_contract(part, fn)
    except (ContractFailure, limits.TimeLimitExceeded) as exc:
        text = str(exc) if isinstance(exc, ContractFailure) else limits.overdue(
            f"the contract checks of your {part}", exc.seconds, [Source("user", spec).label()])
        for name in getattr(exc, "passed", ()):
            print(f"contract: ok    {name}", file=stream)
        print(f"contract: FAIL: {text}", file=stream)
        print(f"\nverdict: your {part} does not honour its contract yet; fix what the line above says and run the "
              f"same command again.", file=stream)
        return EXIT_FAIL
    for name in report.passed:
        print(f"contract: ok    {name}", file=stream)
    print(f"learning: your {part} alone in the reference; pass = {settings.criterion.describe()} within "
          f"{settings.epochs} epochs on seeds {','.join(map(str, seeds))}", file=stream)
    return _learning(part, spec, settings, seeds, workers, stream, pool, time_limit)


def _learning(part: str, spec: str, settings, seeds: Sequence[int], workers: int, stream, pool,
              time_limit: float | None) -> int:
    """The part alone in the reference on every seed; if it fails, the reference alone on the same seeds."""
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
            (alone,) = engine.run_checks([reference_check], settings, seeds, workers_pool,
                                         stop_at_first_failure=True, printer=LearningPrinter(stream),
                                         workers=workers, time_limit=time_limit)
    except engine.BrokenPart as exc:
        print(f"learning: FAIL: {exc}", file=stream)
        return EXIT_FAIL
    if not alone.passed:
        print(f"\nverdict: the reference alone does not meet this criterion either, so it says nothing about your "
              f"{part}: use the default --epochs, --goal and sizes.", file=stream)
        return EXIT_REFERENCE_FAILS
    failing = [r for r in result.results if not getattr(r, "passed", False)]
    best = ", ".join(f"seed {r.seed}: best average {r.best_average:.1f}" for r in failing)
    print(f"\nverdict: FAIL. Your {part} passes every contract check, but the reference does not learn with it "
          f"({best}; the reference alone passes): it computes something subtly different. Compare it with the "
          f"contract in its stub, step by step, on a batch of your own.", file=stream)
    return EXIT_FAIL
