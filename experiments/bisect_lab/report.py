"""The bisect's report: a progress line per check (:class:`Printer`), the table of every check and seed
(:func:`table`) and the verdict that ends it (:func:`verdict`), with the exit code it stands for."""
from __future__ import annotations

import math
import sys
from typing import Sequence

from experiments.bisect_lab.plan import Check, CheckResult, NotRun

EXIT_PASS, EXIT_SUSPECT, EXIT_REFERENCE_FAILS = 0, 1, 3  # bad usage: 2, from experiments.cli.arguments.run_main


def seed_cell(outcome) -> str:
    if isinstance(outcome, dict):  # the worker's raw outcome
        outcome = outcome.get("result", outcome)
    if isinstance(outcome, dict):
        return "error"
    if isinstance(outcome, NotRun):
        return "-"
    if outcome.passed:
        return f"pass@{outcome.epoch}"
    best = outcome.best_average
    where = "fail" if outcome.below is None else f"fail@{len(outcome.returns) - 1}"  # stopped below a floor
    return f"{where} {best:.1f}" if math.isfinite(best) else where


def finished_failures(results: list) -> list:
    """The runs of a check's seeds that ended failing (not those with an error, nor those not waited for)."""
    return [r for r in results if not isinstance(r, (dict, NotRun)) and not r.passed]


class Printer:
    """One progress line per check (rewritten in place on a terminal while its seeds run), then a table."""

    def __init__(self, stream=None):
        self.stream = stream if stream is not None else sys.stdout
        self.live = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._cells: dict = {}
        self._head = ""

    def heading(self, index: int, total: int, check: Check) -> str:
        """The start of a check's line, before its seeds' cells; a subclass may word it its own way."""
        return f"[{index}/{total - 1}] {check.label:<22}"

    def start(self, index: int, total: int, check: Check, seeds: Sequence[int]) -> None:
        self._head = self.heading(index, total, check)
        self._cells = {seed: "..." for seed in seeds}
        self._write_live()

    def seed_done(self, seed: int, outcome) -> None:
        self._cells[seed] = seed_cell(outcome)
        self._write_live()

    def _line(self) -> str:
        return self._head + "  ".join(f"seed {s} {c:<10}" for s, c in self._cells.items())

    def _write_live(self) -> None:
        if self.live:
            self.stream.write("\r\033[K" + self._line())
            self.stream.flush()

    def end(self, index: int, total: int, result: CheckResult) -> None:
        verdict = "PASS" if result.passed else "FAIL"
        line = f"{self._line()}{result.seconds:6.1f} s  {verdict}"
        self.stream.write(("\r\033[K" if self.live else "") + line + "\n")
        self.stream.flush()


def table(results: list[CheckResult], seeds: Sequence[int]) -> str:
    head = ["check", "part inserted", "implementation"] + [f"seed {s}" for s in seeds] + ["seconds", "result"]
    rows = []
    for index, r in enumerate(results):
        sources = dict(r.check.assignment)
        impl = ", ".join(sources[name].label() for name in r.check.inserted) or "reference"
        rows.append([str(index), r.check.label, impl] + [seed_cell(o) for o in r.results]
                    + [f"{r.seconds:.1f}", "pass" if r.passed else "FAIL"])
    widths = [max(len(x) for x in col) for col in zip(head, *rows)]
    fmt = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths)).rstrip()  # noqa: E731
    return "\n".join([fmt(head), "-" * len(fmt(head))] + [fmt(row) for row in rows])


def verdict(results: list[CheckResult], plan: list[Check], settings, one_at_a_time: bool) -> tuple[int, str]:
    """(exit code, the sentence that ends the report)."""
    reference = results[0]
    if not reference.passed:
        failing = finished_failures(reference.results)
        best = ", ".join(f"seed {o.seed}: best {o.best_average:.1f}" for o in failing)
        return EXIT_REFERENCE_FAILS, (
            f"verdict: the reference alone fails the criterion (a {settings.criterion.window}-epoch average of "
            f"{settings.criterion.goal:g} within {settings.epochs} epochs; {best}). The environment, the budget or the "
            f"goal is wrong, not the parts: nothing else was run.")
    failed = [r for r in results[1:] if not r.passed]
    if not failed:
        return EXIT_PASS, "verdict: all parts pass."
    if one_at_a_time:
        names = [r.check.inserted[0] for r in failed]
        passing = [r.check.inserted[0] for r in results[1:] if r.passed]
        tail = f"; {', '.join(passing)} pass alone" if passing else ""
        return EXIT_SUSPECT, (f"verdict: suspect{'s' if len(names) > 1 else ''}: {', '.join(names)} "
                              f"(fail{'s' if len(names) == 1 else ''} alone in the reference){tail}.")
    last = failed[0]
    suspect = last.check.inserted[0]
    before = [r.check.inserted[0] for r in results[1:] if r.passed]
    untried = [c.inserted[0] for c in plan[len(results):]]
    text = f"verdict: suspect: {suspect} (the check fails once it is inserted"
    text += f", after {', '.join(before)} passed)" if before else ")"
    if untried:
        text += f". Not tried: {', '.join(untried)}"
    return EXIT_SUSPECT, text + "."
