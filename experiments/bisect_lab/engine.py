"""Running a plan: each source resolved to an implementation (:func:`resolve`), one seed of a check in a worker
process (:func:`run_one`), the checks of a plan over the seeds (:func:`run_checks`), and a whole bisect with its
report (:func:`bisect`). The worker processes come from :func:`worker_pool`, the one place that makes them;
a run given a time limit that is still running past it is ended there (:mod:`experiments.bisect_lab.limits`)."""
from __future__ import annotations

import concurrent.futures as futures
import contextlib
import importlib
import sys
import threading
import time
from typing import Callable, Iterator, Sequence

from blocs.errors import UsageError, exception_line, stopped_by_signal
from experiments.bisect_lab.limits import TimeLimitExceeded, named, overdue, overdue_run, within
from experiments.bisect_lab.plan import Check, CheckResult, NotRun, Source
from experiments.bisect_lab.report import Printer, table, verdict
from experiments.runs.workers import JobTimedOut, WorkerDied, WorkerPool


def load_factory(spec: str, time_limit: float | None = None) -> Callable:
    """``package.module:factory`` -> the callable; UsageError naming what is wrong (an import still running
    after ``time_limit`` seconds included)."""
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise UsageError(f"expected module:factory such as mypkg.parts:my_collector, got {spec!r}")
    try:
        with within(time_limit):
            module = importlib.import_module(module_name)
    except TimeLimitExceeded as exc:
        raise UsageError(overdue(f"importing module {module_name!r}", exc.seconds, code="the module")) from None
    except BaseException as exc:  # noqa: B902 - the user's module failing at import (GeneratorExit, SystemExit...)
        if stopped_by_signal(exc):
            raise
        raise UsageError(f"cannot import module {module_name!r} ({exception_line(exc)}); check that it is "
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


def import_part(spec: str) -> dict:
    """Worker: import a user's ``module:factory`` (:func:`load_factory`); ``{"usage": message}`` if that fails,
    else ``{"threads": what the threads of the module raised meanwhile}``."""
    thread_errors = watch_threads()  # the module's threads: their failure is the part's
    try:
        load_factory(spec)
    except UsageError as exc:
        return {"usage": str(exc)}
    return {"threads": list(thread_errors)}


def imported(pool: futures.Executor, spec: str, time_limit: float | None) -> list[str]:
    """Import ``spec`` in a worker of ``pool`` (:func:`import_part`), where the module's code cannot reach this
    process: what its threads raised meanwhile. UsageError for a module that does not import, or not within
    ``time_limit``, and for one that ended its worker without a reply."""
    module = spec.partition(":")[0]
    try:
        reply = submit_limited(pool, named(time_limit), import_part, spec).result()
    except JobTimedOut as exc:
        raise UsageError(overdue(f"importing module {module!r}", exc.seconds, code="the module")) from None
    except WorkerDied as exc:
        raise UsageError(f"importing module {module!r} ended its process (exit code {exc.exitcode}) without a word: "
                         f"a module must not end the program that imports it (os._exit, a crash in native code)"
                         ) from None
    if "usage" in reply:
        raise UsageError(reply["usage"])
    return reply["threads"]


def resolve(name: str, source: Source, check_numerics: bool) -> Callable:
    if source.kind == "project":
        from agents.reference import project_parts
        return project_parts.parts(check_numerics)[name]
    if source.kind == "bug":
        from agents.reference.injected_bugs import BUGS
        return BUGS[source.spec].make(check_numerics)
    if source.kind == "user":
        return load_factory(source.spec)
    raise ValueError(f"unknown source {source}")


def run_one(assignment: tuple, settings, seed: int) -> dict:
    """Worker: build the parts of ``assignment`` into the reference and run the criterion on one seed."""
    from agents.reference import harness, parts as reference_parts

    start, thread_errors = time.time(), watch_threads()
    hint = "" if settings.checks else " (checks are off: without --no-checks the part at fault is named)"
    try:
        parts = harness.Parts(**{name: resolve(name, source, settings.checks) for name, source in assignment})
        result = harness.train(parts, settings, seed)
    except reference_parts.PartError as exc:
        sources = dict(assignment)
        where = f" ({sources[exc.part].label()})" if exc.part in sources else ""
        return {"seed": seed, "error": f"{exc}{where}{hint}", "start": start, "end": time.time()}
    except UsageError as exc:
        return {"seed": seed, "error": str(exc), "start": start, "end": time.time()}
    except Exception as exc:  # e.g. TensorFlow refusing a feed: reported on one line, not as a trace
        return {"seed": seed, "error": f"a run failed with {exception_line(exc)}{hint}", "start": start,
                "end": time.time()}
    except BaseException as exc:  # noqa: B902 - user code ending the process, or raising KeyboardInterrupt
        if stopped_by_signal(exc):  # itself (outside a part's call): the parts' failure, not a pass nor a stop
            raise
        return {"seed": seed, "error": _escaped(exc, assignment), "start": start, "end": time.time()}
    if thread_errors:
        users = ", ".join(user_labels(assignment)) or "no user part"
        return {"seed": seed, "error": f"a thread that user code started ({users}) raised {thread_errors[0]} during "
                                       f"the run; what a part's threads raise is the part's failure",
                "start": start, "end": time.time()}
    return {"seed": seed, "result": result, "start": start, "end": time.time()}


_THREAD_ERRORS: list[str] = []
"""What the threads of this worker raised since :func:`watch_threads`, one line each."""


def watch_threads(keep: bool = False) -> list[str]:
    """Worker: from now on a thread that raises (one that user code started) is recorded in the list returned,
    emptied now unless ``keep``, instead of being printed as a traceback on the command's stderr."""
    if not keep:
        _THREAD_ERRORS.clear()
    threading.excepthook = _record_thread_error
    return _THREAD_ERRORS


def _record_thread_error(args) -> None:
    """threading's excepthook while :func:`watch_threads` watches (SystemExit ends a thread quietly, as with
    Python's own hook)."""
    if not issubclass(args.exc_type, SystemExit):
        _THREAD_ERRORS.append(args.exc_type.__name__ if args.exc_value is None else exception_line(args.exc_value))


def _escaped(exc: BaseException, assignment: tuple) -> str:
    """The error of a run that user code ended with ``exc``, not an Exception (sys.exit, its own
    KeyboardInterrupt or BaseException) outside a part's call."""
    users = ", ".join(user_labels(assignment)) or "no user part"
    what = f"called sys.exit({exc.code!r})" if isinstance(exc, SystemExit) else f"raised {exception_line(exc)}"
    must = "raise or return, not exit" if isinstance(exc, SystemExit) else "return, or raise an Exception"
    return f"user code {what} during the run ({users}); a part must {must}"


def user_labels(assignment: tuple) -> list[str]:
    """The labels of the user's parts in ``assignment`` (``user module:factory``)."""
    return [source.label() for _, source in assignment if source.kind == "user"]


def user_code(check: Check, settings) -> list[str]:
    """The labels of the user code a run of ``check`` runs: its user parts, and the env when it is one from a
    user's module (``env 'module:Name-v0'``)."""
    return user_labels(check.assignment) + ([f"env {settings.env_id!r}"] if ":" in settings.env_id else [])


RUN_MODULES = ("agents.reference.harness", "agents.reference.project_parts", "agents.reference.injected_bugs")
"""What :func:`run_one` imports, imported by each worker as it starts (before its first run)."""


@contextlib.contextmanager
def worker_pool(workers: int, pool: futures.Executor | None = None,
                warm: int | None = None) -> Iterator[futures.Executor]:
    """The processes the runs go to: ``pool`` when the caller shares one (it stays open), else ``workers``
    workers of :class:`experiments.runs.workers.WorkerPool` of their own, ``warm`` of them (None: all) started
    at once (their start overlaps what the command does before its first run), ended at once on leaving: the
    runs still going then are moot (a check another seed decided, a broken part, Ctrl-C)."""
    if pool is not None:
        yield pool
        return
    own = WorkerPool(workers, preload=RUN_MODULES).warm(warm)
    try:
        yield own
    finally:  # a run still going now is moot (its check was decided by another seed): not waited for
        own.terminate()
        own.shutdown(wait=True, cancel_futures=True)


# --- running the plan -------------------------------------------------------------------------------------

class BrokenPart(Exception):
    """A part broke its signature: the bisect stops, the message names the part."""


def run_checks(plan: list[Check], settings, seeds: Sequence[int], pool: futures.Executor,
               stop_at_first_failure: bool, printer: Printer, cache: dict | None = None,
               workers: int = 2, time_limit: float | None = None) -> list[CheckResult]:
    """Run every check of ``plan`` on every seed; a failing check ends a cumulative plan.

    Checks that do not depend on each other (each part alone) are all queued at once. Cumulative checks are
    queued one ahead only when the seeds leave a worker idle (3 seeds on 2 workers), so little work is
    thrown away when a check fails; with ``stop_at_first_failure``, the first seed that fails decides its
    check, and the seeds not finished then are :class:`~experiments.bisect_lab.plan.NotRun`. Runs are
    deterministic (one TF thread, seeded graph and env), so ``cache`` may carry results between calls: a run
    with the same parts, seed and settings is not repeated.
    A run still going ``time_limit`` seconds after it started is ended (when ``pool`` can end it: a
    :class:`~experiments.runs.workers.WorkerPool`), and the check's user parts are named as broken.
    """
    cache = {} if cache is None else cache
    ahead = len(plan) if not stop_at_first_failure else (1 if len(seeds) % workers else 0)
    queued: list[dict] = []

    def queue_until(index):
        while len(queued) <= min(index, len(plan) - 1):
            check = plan[len(queued)]
            queued.append({seed: cache.get(_key(check, seed, settings)) or
                           submit_limited(pool, time_limit, run_one, check.assignment, settings, seed)
                           for seed in seeds})

    done: list[CheckResult] = []
    since = time.perf_counter()
    try:
        for index, check in enumerate(plan):
            queue_until(index + ahead)
            tasks = queued[index]
            printer.start(index, len(plan), check, seeds)
            outcomes = _wait_for(tasks, printer, check.label, user_code(check, settings), stop_at_first_failure)
            errors = [o for o in outcomes.values() if isinstance(o, dict) and "error" in o]
            now = time.perf_counter()
            result = CheckResult(check, [_result_of(outcomes[s]) for s in seeds], now - since)
            since = now
            if not errors:
                cache.update({_key(check, s, settings): outcomes[s] for s in seeds
                              if not isinstance(outcomes[s], NotRun)})
            printer.end(index, len(plan), result)
            done.append(result)
            if errors:
                raise BrokenPart(errors[0]["error"])
            if not result.passed and (index == 0 or stop_at_first_failure):
                break
    finally:
        _cancel(queued)
    return done


def _key(check: Check, seed: int, settings) -> tuple:
    """What makes two runs the same run (the cache's key): the parts, the seed and the settings."""
    return tuple(sorted(check.assignment)), seed, settings


def _cancel(queued: list[dict]) -> None:
    """Cancel the queued runs that have not started (a run under way goes on to its end)."""
    for tasks in queued:
        for task in tasks.values():
            if isinstance(task, futures.Future):
                task.cancel()


def submit_limited(pool: futures.Executor, seconds: float | None, function, *args) -> futures.Future:
    """``pool.submit``, with the time limit where the pool can hold a job to one."""
    limited = getattr(pool, "submit_within", None)
    return limited(seconds, function, *args) if limited is not None else pool.submit(function, *args)


def _wait_for(tasks: dict, printer: Printer, label: str, users: list[str], first_failure_decides: bool) -> dict:
    """Seed -> outcome of one check's runs (a cached outcome, or a run's as it ends), each shown as it comes;
    a run ended at the time limit names the user code it runs (``users``) and check ``label``. With
    ``first_failure_decides``, a seed that fails (or errs) ends the wait: the runs not started are cancelled,
    and every seed not finished is :class:`NotRun`."""
    outcomes = {}
    pending = {task: seed for seed, task in tasks.items() if isinstance(task, futures.Future)}
    for seed, task in tasks.items():
        if not isinstance(task, futures.Future):
            outcomes[seed] = task
            printer.seed_done(seed, task)
    decided = first_failure_decides and any(_failed(o) for o in outcomes.values())
    for task in [] if decided else futures.as_completed(pending):
        seed = pending[task]
        try:
            outcomes[seed] = task.result()
        except WorkerDied as exc:  # killed, out of memory, a crash in native code: the pool has replaced it
            outcomes[seed] = {"seed": seed, "error": f"seed {seed}'s run ended: {exc}"}
        except JobTimedOut as exc:  # its worker was killed at the limit, and replaced
            outcomes[seed] = {"seed": seed, "error": overdue_run(label, seed, exc.seconds, users)}
        printer.seed_done(seed, outcomes[seed])
        if first_failure_decides and _failed(outcomes[seed]):
            break
    for task, seed in pending.items():
        if seed not in outcomes:
            task.cancel()
            outcomes[seed] = NotRun(seed)
            printer.seed_done(seed, outcomes[seed])
    return outcomes


def _failed(outcome: dict) -> bool:
    """Whether a run's outcome is an error or a failing result."""
    return "error" in outcome or not outcome["result"].passed


def _result_of(outcome):
    """What a check's results hold for one seed: the run's Result, its error (a dict), or NotRun."""
    return outcome if isinstance(outcome, NotRun) else outcome.get("result", outcome)


def bisect(plan: list[Check], settings, seeds: Sequence[int], workers: int = 2, one_at_a_time: bool = False,
           pool: futures.Executor | None = None, stream=None, cache: dict | None = None,
           time_limit: float | None = None) -> tuple[int, list]:
    """Run the plan, print the progress lines, the table and the verdict; (exit code, results). A run past
    ``time_limit`` seconds is a broken part (UsageError naming the check's user parts)."""
    stream = stream if stream is not None else sys.stdout
    start = time.perf_counter()
    with worker_pool(workers, pool) as runs:
        try:
            results = run_checks(plan, settings, seeds, runs, stop_at_first_failure=not one_at_a_time,
                                 printer=Printer(stream), cache=cache, workers=workers, time_limit=time_limit)
        except BrokenPart as exc:
            raise UsageError(str(exc)) from None
        # The report comes before the pool is left (a pool of the bisect's own then ends any run still going,
        # for a check a failure made moot); the time is that of the checks, the sum of the seconds column.
        code, sentence = verdict(results, plan, settings, one_at_a_time)
        print("", file=stream)
        print(table(results, seeds), file=stream)
        print(f"\n{sentence}", file=stream)
        print(f"{len(results)} check(s) in {time.perf_counter() - start:.0f} s", file=stream, flush=True)
    return code, results
