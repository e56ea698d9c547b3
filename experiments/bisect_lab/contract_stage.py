"""An exercise's contract stage, where the learner's code cannot reach the judge: the solution's module is
imported and every contract call made in a worker process of its own (:func:`experiments.bisect_lab.engine.
imported`, :func:`probe_part`), which sends back what the calls gave as plain data; the judge compares it with
the right answers in the command's process, where the learner's code never ran
(:mod:`experiments.bisect_lab.contract_base`). Neither imports TensorFlow for a numpy part (returns, batching,
collector): the worker of such a part makes no session (:func:`start_worker`), and no judge needs it.

The worker is killed when the stage ends, and at the stage's limit (:func:`experiments.bisect_lab.limits.
contract_limit`) if the solution is still running: a thread it started, a loop that catches everything, a
solution that plays with SIGALRM or ends the process cannot keep the command alive or fake a verdict. A worker
that ends without a reply (``os._exit``, a crash in native code) is named in one line, as a part that does not
honour its signature is (exit code 2)."""
from __future__ import annotations

import concurrent.futures as futures
import contextlib
from typing import Callable, Iterator

from agents.reference.names import GRAPH_PARTS
from blocs.errors import UsageError, message_line, stopped_by_signal
from experiments.bisect_lab import contracts, limits
from experiments.bisect_lab.contract_base import ContractFailure, Probe, Report
from experiments.bisect_lab.engine import imported, load_factory, submit_limited, watch_threads
from experiments.bisect_lab.plan import Source
from experiments.runs.workers import JobTimedOut, WorkerDied, WorkerPool


# --- in the worker ------------------------------------------------------------------------------------------

def probe_part(part: str, spec: str) -> dict:
    """Worker: the probe of ``part`` on the learner's function: ``{"entries": its record}``, plain data. What
    breaks outside the learner's calls (the checks' own code, after the learner's changed what it shares with
    them) ends the record as a failure naming it."""
    record, thread_errors = Probe(), watch_threads(keep=True)  # and those since the import
    try:
        contracts.probe(part, load_factory(spec), record)
    except BaseException as exc:  # noqa: B902 - a user's SystemExit or KeyboardInterrupt included
        if stopped_by_signal(exc):
            raise
        record.failed(ContractFailure(
            f"the contract checks of your {part} raised {type(exc).__name__} outside its calls "
            f"({message_line(exc, empty='no message')}): a solution must not change what it shares with the checks "
            f"(numpy, TensorFlow, the project's modules)"))
    if record.error is None and thread_errors:
        record.failed(ContractFailure(f"a thread that your {part} started raised {thread_errors[0]}; what a part's "
                                      f"threads raise is the part's failure"))
    return {"entries": record.entries}


# --- in the command's process -------------------------------------------------------------------------------

def stage_modules(part: str) -> tuple:
    """What the stage's worker of ``part`` imports as it starts, before the learner's module: this module and the
    part's probe (:data:`~experiments.bisect_lab.contracts.PROBE_MODULES`), with TensorFlow for a graph part
    (whose worker makes its first session before them). The contracts, numpy and TensorFlow are then the
    project's own when the probe's conversions are taken (``contract_base.plain``)."""
    return "experiments.bisect_lab.contract_stage", contracts.PROBE_MODULES[part]


def start_worker(part: str) -> WorkerPool:
    """The stage's worker of exercise ``part``, started now: its start overlaps what the command does before the
    stage. A graph part's worker imports TensorFlow and makes its first session as the runs' workers do; a
    numpy part's imports no TensorFlow (unless the learner's module does)."""
    return WorkerPool(1, preload=stage_modules(part), tensorflow=part in GRAPH_PARTS).warm()


def end(pool: WorkerPool) -> None:
    """Kill the stage's worker, whatever its code left running (again: a no-op)."""
    pool.terminate(kill=True)
    pool.shutdown(wait=True, cancel_futures=True)


@contextlib.contextmanager
def stage_worker(part: str) -> Iterator[WorkerPool]:
    """:func:`start_worker` of ``part``, ended on leaving (the stage itself ends it as soon as it is over)."""
    pool = start_worker(part)
    try:
        yield pool
    finally:
        end(pool)


def contract_report(part: str, spec: str, time_limit: float | None, pool: WorkerPool | None = None,
                    on_imported: Callable[[], None] | None = None) -> Report:
    """The contract stage of exercise ``part`` on ``spec`` (``module:function``) in ``pool``, the worker of
    :func:`start_worker` of ``part`` (None: one started now), which it ends: the judge's report.
    ``on_imported`` is called once the solution's module is imported (the worker's start is then over).
    UsageError for a module that does not import (or not within ``time_limit``) and for a worker that ended
    without a reply; ContractFailure for a failed check and for contract checks past their limit."""
    user = Source("user", spec).label()
    what = f"the contract checks of your {part} ({user})"
    runs = start_worker(part) if pool is None else pool
    try:
        imported(runs, spec, time_limit)  # what its threads raised is the probe's (probe_part)
        if on_imported is not None:
            on_imported()
        reply = _result(submit_limited(runs, limits.contract_limit(time_limit), probe_part, part, spec),
                        lambda seconds: ContractFailure(limits.overdue(f"the contract checks of your {part}", seconds,
                                                                       [user])),
                        lambda code: UsageError(f"{what} ended their process (exit code {code}) with no verdict: a "
                                                f"solution must return or raise, never end the process it runs in "
                                                f"(os._exit, a crash in native code)"))
    finally:
        end(runs)
    return contracts.judge(part, reply["entries"])


def _result(future: futures.Future, timed_out: Callable[[float], Exception],
            died: Callable[[int | None], Exception]) -> dict:
    """The job's reply; past its limit, ``timed_out(seconds)`` is raised, and ``died(exit code)`` when its
    worker ended without a reply."""
    try:
        return future.result()
    except JobTimedOut as exc:
        raise timed_out(exc.seconds) from None
    except WorkerDied as exc:
        raise died(exc.exitcode) from None
