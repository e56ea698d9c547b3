"""The essay's debugging procedure as a command: ``python -m experiments.bisect``.

1. Turn a working reference into an integration test (:mod:`agents.reference`; check 0 runs it alone).
2. Substitute your parts into it one at a time, re-running the test after each, until it fails: the last
   part inserted is the suspect. ``--one-at-a-time`` tries each part alone in the reference instead.

The parts inserted are the project's (:mod:`agents.project_parts`), a user's (``--part NAME=module:factory``)
or a known-broken one (``--inject BUG``). Every check runs the criterion on every seed, seeds in parallel
processes. Exit code 0: all parts pass; 1: a suspect is named; 2: bad usage, or a part that does not honour
its signature; 3: the reference itself fails (the environment, the budget or the goal is wrong).
"""
from __future__ import annotations

import argparse
import concurrent.futures as futures
import dataclasses
import importlib
import math
import multiprocessing
import os
import signal
import sys
import time
from typing import Callable, NamedTuple, Sequence

from agents.reference_names import PART_NAMES, REFERENCE_FIELDS
from blocs.errors import UsageError
from blocs.config import SEED_LIMIT
from blocs.criterion import WINDOW
from experiments.cli import ArgumentParser, add_config_arguments, config_from_args, int_list, run_main_interruptible

PROG = "python -m experiments.bisect"

EXIT_PASS, EXIT_SUSPECT, EXIT_REFERENCE_FAILS = 0, 1, 3  # bad usage: 2, from experiments.cli.run_main


class Source(NamedTuple):
    """Where the implementation of a part comes from; plain strings, so it travels to worker processes."""

    kind: str
    """``reference``, ``project``, ``user`` or ``bug``."""
    spec: str = ""
    """``module:factory`` for a user part, the bug's name for an injected one."""

    def label(self) -> str:
        return {"reference": "reference", "project": "project", "user": f"user {self.spec}",
                "bug": f"project with bug {self.spec}"}[self.kind]


@dataclasses.dataclass(frozen=True)
class Check:
    """One run of the criterion: which parts replace the reference's, over every seed."""

    label: str
    """What this check inserted, e.g. ``+ collector``."""
    inserted: tuple
    """Names of the parts inserted at this check (for the verdict)."""
    assignment: tuple
    """``(part, Source)`` pairs for the parts that are not the reference's."""


@dataclasses.dataclass
class CheckResult:
    check: Check
    results: list
    """One ``agents.reference.Result`` per seed (or a dict with an ``error`` for a broken part)."""
    seconds: float
    """Wall-clock from the end of the previous check (for check 0: from the start) to the end of this one:
    how long the bisect waited for it. Runs queued ahead overlap earlier checks, so this is not a run's
    duration, but the column adds up to the time of the whole bisect."""

    @property
    def passed(self) -> bool:
        return all(getattr(r, "passed", False) for r in self.results)


# --- the plan ---------------------------------------------------------------------------------------------

def plan_checks(order: Sequence[str], candidates: dict, one_at_a_time: bool) -> list[Check]:
    """Check 0 is the reference alone; then the parts of ``order``, cumulatively or each one alone."""
    checks = [Check("reference alone", (), ())]
    inserted: list = []
    for name in order:
        if one_at_a_time:
            checks.append(Check(f"{name} alone", (name,), ((name, candidates[name]),)))
        else:
            inserted.append((name, candidates[name]))
            checks.append(Check(f"+ {name}", (name,), tuple(inserted)))
    return checks


def candidate_sources(parts: dict[str, str], inject: str | None) -> dict[str, Source]:
    """Part -> the implementation under test: the project's, unless ``--part`` or ``--inject`` says otherwise."""
    candidates = {name: Source("project") for name in PART_NAMES}
    if inject is not None:
        from agents.injected_bugs import BUGS
        candidates[BUGS[inject].part] = Source("bug", inject)
    for name, spec in parts.items():
        candidates[name] = Source("user", spec)
    return candidates


# --- resolving sources to implementations (in the worker processes) ---------------------------------------

def load_factory(spec: str) -> Callable:
    """``package.module:factory`` -> the callable; UsageError naming what is wrong."""
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise UsageError(f"expected module:factory such as mypkg.parts:my_collector, got {spec!r}")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # the user's module failing at import is a usage problem, reported on one line
        raise UsageError(f"cannot import module {module_name!r} ({type(exc).__name__}: {exc}); check that it is "
                         f"importable from the current directory") from None
    target = module
    for piece in attr.split("."):
        if not hasattr(target, piece):
            raise UsageError(f"module {module_name!r} has no attribute {attr!r}")
        target = getattr(target, piece)
    if not callable(target):
        raise UsageError(f"{spec!r} is not callable (it is a {type(target).__name__} value); name a function or a "
                         f"class")
    return target


def resolve(name: str, source: Source, check_numerics: bool) -> Callable:
    if source.kind == "project":
        from agents import project_parts
        return project_parts.parts(check_numerics)[name]
    if source.kind == "bug":
        from agents.injected_bugs import BUGS
        return BUGS[source.spec].make(check_numerics)
    if source.kind == "user":
        return load_factory(source.spec)
    raise ValueError(f"unknown source {source}")


def run_one(assignment: tuple, settings, seed: int) -> dict:
    """Worker: build the parts of ``assignment`` into the reference and run the criterion on one seed."""
    from agents import reference

    start = time.time()
    hint = "" if settings.checks else " (checks are off: without --no-checks the part at fault is named)"
    try:
        parts = reference.Parts(**{name: resolve(name, source, settings.checks) for name, source in assignment})
        result = reference.train(parts, settings, seed)
    except reference.PartError as exc:
        sources = dict(assignment)
        where = f" ({sources[exc.part].label()})" if exc.part in sources else ""
        return {"seed": seed, "error": f"{exc}{where}{hint}", "start": start, "end": time.time()}
    except UsageError as exc:
        return {"seed": seed, "error": str(exc), "start": start, "end": time.time()}
    except Exception as exc:  # e.g. TensorFlow refusing a feed: reported on one line, not as a trace
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        return {"seed": seed, "error": f"a run failed with {type(exc).__name__}: {text}{hint}", "start": start,
                "end": time.time()}
    return {"seed": seed, "result": result, "start": start, "end": time.time()}


def _warm_up() -> None:
    # Ctrl-C reaches the whole process group; the bisect itself answers it and ends the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import blocs.tf1  # noqa: F401  (pay TensorFlow's import once per worker, before the first check)


def make_pool(workers: int) -> futures.ProcessPoolExecutor:
    """Worker processes (spawned: TensorFlow does not survive a fork), each importing TF once."""
    return futures.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                       initializer=_warm_up)


def end_workers(pool: futures.ProcessPoolExecutor) -> None:
    """Stop the workers now (they ignore Ctrl-C), without waiting for the runs they are in."""
    for process in list(getattr(pool, "_processes", {}).values()):
        process.terminate()


# --- running the plan -------------------------------------------------------------------------------------

class BrokenPart(Exception):
    """A part broke its signature: the bisect stops, the message names the part."""


def run_checks(plan: list[Check], settings, seeds: Sequence[int], pool: futures.Executor,
               stop_at_first_failure: bool, printer: "Printer", cache: dict | None = None,
               workers: int = 2) -> list[CheckResult]:
    """Run every check of ``plan`` on every seed; a failing check ends a cumulative plan.

    Checks that do not depend on each other (each part alone) are all queued at once. Cumulative checks are
    queued one ahead only when the seeds leave a worker idle (3 seeds on 2 workers), so little work is
    thrown away when a check fails. Runs are deterministic (one TF thread, seeded graph and env), so
    ``cache`` may carry results between calls: a run with the same parts, seed and settings is not repeated.
    """
    cache = {} if cache is None else cache
    ahead = len(plan) if not stop_at_first_failure else (1 if len(seeds) % workers else 0)
    queued: list[dict] = []

    def key(check, seed):
        return tuple(sorted(check.assignment)), seed, settings

    def queue_until(index):
        while len(queued) <= min(index, len(plan) - 1):
            check = plan[len(queued)]
            queued.append({seed: cache.get(key(check, seed)) or pool.submit(run_one, check.assignment, settings, seed)
                           for seed in seeds})

    done: list[CheckResult] = []
    since = time.perf_counter()
    try:
        for index, check in enumerate(plan):
            queue_until(index + ahead)
            tasks = queued[index]
            printer.start(index, len(plan), check, seeds)
            outcomes = {}
            pending = {task: seed for seed, task in tasks.items() if isinstance(task, futures.Future)}
            for seed, task in tasks.items():
                if not isinstance(task, futures.Future):
                    outcomes[seed] = task
                    printer.seed_done(seed, task)
            for task in futures.as_completed(pending):
                seed = pending[task]
                outcomes[seed] = task.result()
                printer.seed_done(seed, outcomes[seed])
            errors = [o for o in outcomes.values() if "error" in o]
            now = time.perf_counter()
            result = CheckResult(check, [outcomes[s].get("result", outcomes[s]) for s in seeds], now - since)
            since = now
            if not errors:
                for seed in seeds:
                    cache[key(check, seed)] = outcomes[seed]
            printer.end(index, len(plan), result)
            done.append(result)
            if errors:
                raise BrokenPart(errors[0]["error"])
            if not result.passed and (index == 0 or stop_at_first_failure):
                break
    finally:
        for tasks in queued:
            for task in tasks.values():
                if isinstance(task, futures.Future):
                    task.cancel()
    return done


# --- output -----------------------------------------------------------------------------------------------

def seed_cell(outcome) -> str:
    if isinstance(outcome, dict):  # the worker's raw outcome
        outcome = outcome.get("result", outcome)
    if isinstance(outcome, dict):
        return "error"
    if outcome.passed:
        return f"pass@{outcome.epoch}"
    best = outcome.best_average
    return f"fail {best:.1f}" if math.isfinite(best) else "fail"


class Printer:
    """One progress line per check (rewritten in place on a terminal while its seeds run), then a table."""

    def __init__(self, stream=None):
        self.stream = stream if stream is not None else sys.stdout
        self.live = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._cells: dict = {}
        self._head = ""

    def start(self, index: int, total: int, check: Check, seeds: Sequence[int]) -> None:
        self._head = f"[{index}/{total - 1}] {check.label:<22}"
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
        failing = [o for o in reference.results if not o.passed]
        best = ", ".join(f"seed {o.seed}: best {o.best_average:.1f}" for o in failing)
        return EXIT_REFERENCE_FAILS, (
            f"verdict: the reference alone fails the criterion (a {settings.criterion.window}-epoch average of "
            f"{settings.criterion.goal:g} within {settings.epochs} epochs; {best}). The environment, the budget or the goal "
            f"is wrong, not the parts: nothing else was run.")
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


def bug_list() -> str:
    from agents.injected_bugs import BUGS
    width = max(len(name) for name in BUGS)
    return "\n".join(f"{name:<{width}}  {bug.part:<10}  {bug.summary}" for name, bug in BUGS.items())


# --- command line -----------------------------------------------------------------------------------------

def part_assignment(text: str) -> tuple[str, str]:
    name, sep, spec = text.partition("=")
    if not sep or ":" not in spec:
        raise argparse.ArgumentTypeError(f"expected NAME=module:factory such as collector=mypkg.parts:Collector, "
                                         f"got {text!r}")
    if name not in PART_NAMES:
        raise argparse.ArgumentTypeError(f"unknown part {name!r}; parts: {', '.join(PART_NAMES)}")
    return name, spec


def name_list(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in PART_NAMES]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown part(s) {', '.join(unknown)}; parts: {', '.join(PART_NAMES)}")
    if len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"a part is listed twice in {text!r}")
    if not names:
        raise argparse.ArgumentTypeError("expected at least one part")
    return names


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description=(
        "The essay's debugging procedure: run a plain reference REINFORCE as an integration test, then insert "
        "parts into it (cumulatively, or one at a time) until the test fails; the last part inserted is the "
        "suspect."))
    p.add_argument("--seeds", type=int_list, default=(0, 1, 2), metavar="0,1,2",
                   help="seeds; every one must pass (default: 0,1,2)")
    p.add_argument("--goal", type=float, metavar="R",
                   help="the moving average of the batch mean return must reach this (default: the preset's "
                        "learning target, 195 for essay-cartpole)")
    p.add_argument("--window", type=int, metavar="N",
                   help=f"epochs in the moving average (default: the preset's target's, {WINDOW})")
    p.add_argument("--order", type=name_list, default=PART_NAMES, metavar="PARTS",
                   help=f"parts to insert, in order (default: {','.join(PART_NAMES)})")
    p.add_argument("--one-at-a-time", action="store_true",
                   help="try each part alone in the reference instead of inserting them cumulatively")
    p.add_argument("--part", type=part_assignment, action="append", default=[], metavar="NAME=module:factory",
                   help="use your own implementation of a part (repeatable); see agents/reference.py for the "
                        "signatures")
    p.add_argument("--inject", metavar="BUG", help="insert a known-broken project part; --inject list lists them")
    p.add_argument("--exercise", type=part_assignment, metavar="PART=module:function",
                   help="check your solution of an exercise (docs/exercises/<part>.py): its contract, then the part "
                        "alone in the reference on every seed")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="parallel processes (default: the number of seeds, at most the number of CPUs)")
    add_config_arguments(p, only=REFERENCE_FIELDS + ("check_numerics",))
    return p


def settings_from_args(args):
    """The reference's settings: the ``--config`` preset with the flags given, and its target's criterion
    (``--goal``, ``--window`` override it); UsageError if the preset is not the reference's algorithm."""
    from agents.reference import ALGORITHM, Settings
    from blocs.criterion import Criterion
    from experiments.configs import TARGETS

    config = config_from_args(args)
    other = [f"{name}={getattr(config, name)!r}" for name, value in ALGORITHM.items() if getattr(config, name) != value]
    if other:
        raise UsageError(f"preset {args.config!r} has {', '.join(other)}, which the reference (plain REINFORCE with "
                         f"reward-to-go, a tanh MLP, no baseline) has no part for; choose another --config")
    target = TARGETS[args.config].criterion
    goal = target.goal if args.goal is None else args.goal
    window = target.window if args.window is None else args.window
    if not math.isfinite(goal):
        raise UsageError(f"invalid --goal {goal}: must be finite")
    if window < 1:
        raise UsageError(f"invalid --window {window}: must be >= 1")
    if config.epochs < window:
        raise UsageError(f"invalid --epochs {config.epochs}: must be >= {window} (the criterion's window)")
    return Settings.from_config(config, Criterion(goal, window))


def default_settings():
    """The settings of ``python -m experiments.bisect`` without flags (the essay-cartpole preset)."""
    return settings_from_args(build_parser().parse_args([]))


def main(argv: list[str] | None = None, pool: futures.Executor | None = None, cache: dict | None = None) -> int:
    """The command; ``pool`` (worker processes) and ``cache`` (see :func:`run_checks`) may be shared by callers."""
    args = build_parser().parse_args(argv)
    if args.inject == "list":
        print(bug_list())
        return EXIT_PASS
    from agents.injected_bugs import BUGS  # numpy only, no TensorFlow

    if args.inject is not None and args.inject not in BUGS:
        raise UsageError(f"unknown bug {args.inject!r}; choose one of {', '.join(BUGS)} (or list)")
    seeds = tuple(args.seeds)
    if not seeds or min(seeds) < 0 or max(seeds) >= SEED_LIMIT or len(set(seeds)) != len(seeds):
        raise UsageError(f"--seeds: expected distinct seeds >= 0 and < 2**63, "
                         f"got {','.join(map(str, seeds)) or 'none'}")
    settings = settings_from_args(args)
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"invalid --workers {args.workers}: must be >= 1")
    user_parts = dict(args.part)
    if len(user_parts) != len(args.part):
        raise UsageError("--part: a part is given twice")
    if args.inject is not None and BUGS[args.inject].part in user_parts:
        raise UsageError(f"--inject {args.inject} breaks the {BUGS[args.inject].part} part, which --part replaces")
    from blocs.envs import make_vector_env

    import gymnasium as gym

    env = make_vector_env(settings.env_id, 1)  # an unknown id or an unsupported space is a usage error, now
    action_space = env.single_action_space
    env.close()
    if not isinstance(action_space, gym.spaces.Discrete):
        raise UsageError(f"{settings.env_id}: action space {action_space} is not supported by the bisect; its reference "
                         f"is the essay's categorical policy, for Discrete action spaces")
    if args.exercise is not None and (user_parts or args.inject is not None or args.one_at_a_time
                                      or args.order != PART_NAMES):
        raise UsageError("--exercise checks one part alone: it cannot be combined with --part, --inject, --order "
                         "or --one-at-a-time")
    for spec in user_parts.values():
        load_factory(spec)  # fails now, on one line, rather than in every worker
    workers = args.workers or max(1, min(len(seeds), os.cpu_count() or 1))
    if args.exercise is not None:
        from experiments import exercises

        part, spec = args.exercise
        return exercises.run(part, spec, settings, seeds, workers, sys.stdout, pool=pool)
    candidates = candidate_sources(user_parts, args.inject)
    plan = plan_checks(args.order, candidates, args.one_at_a_time)
    mode = "each part alone in the reference" if args.one_at_a_time else "parts inserted cumulatively"
    print(f"bisect on {settings.env_id}: {mode}; pass = {settings.criterion.describe()} within "
          f"{settings.epochs} epochs on seeds {','.join(map(str, seeds))}; {workers} worker process(es)")
    code, _ = bisect(plan, settings, seeds, workers=workers, one_at_a_time=args.one_at_a_time, pool=pool,
                     cache=cache)  # Ctrl-C: see entry()
    return code


def bisect(plan: list[Check], settings, seeds: Sequence[int], workers: int = 2, one_at_a_time: bool = False,
           pool: futures.Executor | None = None, stream=None, cache: dict | None = None) -> tuple[int, list]:
    """Run the plan, print the progress lines, the table and the verdict; (exit code, results)."""
    stream = stream if stream is not None else sys.stdout
    own_pool = pool is None
    pool = make_pool(workers) if own_pool else pool
    start = time.perf_counter()
    try:
        try:
            results = run_checks(plan, settings, seeds, pool, stop_at_first_failure=not one_at_a_time,
                                 printer=Printer(stream), cache=cache, workers=workers)
        except BrokenPart as exc:
            raise UsageError(str(exc)) from None
        # The report comes before the pool's shutdown, which waits for any run already started for a check
        # that a failure made moot; the time is that of the checks, the sum of the seconds column.
        code, sentence = verdict(results, plan, settings, one_at_a_time)
        print("", file=stream)
        print(table(results, seeds), file=stream)
        print(f"\n{sentence}", file=stream)
        print(f"{len(results)} check(s) in {time.perf_counter() - start:.0f} s", file=stream, flush=True)
    except KeyboardInterrupt:
        if own_pool:
            end_workers(pool)
        raise
    finally:
        if own_pool:
            pool.shutdown(wait=True, cancel_futures=True)
    return code, results


def entry(argv: list[str] | None = None) -> int:
    """The command, with Ctrl-C ending it in one line (exit 130) and its worker processes with it."""
    return run_main_interruptible(main, argv, PROG, "no verdict (the checks finished so far are above)")


if __name__ == "__main__":
    sys.exit(entry())
