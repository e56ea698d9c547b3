"""The time limit on user code (``--time-limit``): a part or an exercise's solution that never returns ends the
bisect with one line naming it, instead of hanging it with no word.

- A run of a check (one seed, in a worker process) and the import of a user's module for ``--part`` (in the
  first worker ready, before the runs) are given the limit by the pool, which kills its worker past it and
  starts another (:meth:`experiments.runs.workers.WorkerPool.submit_within`).
- User code called in the command's own process (making the env) is interrupted there by SIGALRM
  (:func:`within`): Python code stops at once, wherever it is looping or sleeping; a single call into native
  code (one TensorFlow op) is only stopped once it returns.
- An exercise's solution never runs in the command's process: its import and its contract checks run in a
  worker of their own, killed at the stage's limit (:func:`contract_limit`), its learning check in the pool's
  workers, each run held to :func:`learning_limit`. Each stage's limit fits what a right part takes there, and
  ``--time-limit`` can only shorten it; the verdict names the limit that ended it (:class:`Limit`).
"""
from __future__ import annotations

import contextlib
import signal
import threading
from typing import Iterator, Sequence

DEFAULT_TIME_LIMIT = 600.0
"""Seconds. Measured on the project's 2-core machine (docs/debugging.md, "How long it takes"): one run of a
check, the full 50-epoch budget included, takes 4-5 s alone; 8-22 s when two run at once beside other work
(load average 6-8); about 50 s at most when the cores were four to five times oversubscribed. 600 s is more
than ten times the slowest of those, room for a part that is slower than the reference's, and still ends a
part that never returns within 10 minutes."""

MAX_TIME_LIMIT = 1e6
"""Seconds (11 days): well within what the timers used can wait (multiprocessing's refuses 1e9 s)."""

FLAG_HELP = ("seconds that one run of a check (one seed), or a step of user code in this process (importing a "
             "module, making the env, the contract checks), may take before its user code is called stuck and "
             "the command ends, naming it (default: %(default)g; a run takes 4-50 s on a 2-core machine, idle to "
             "heavily loaded: raise it for a much larger --epochs or --batch-size)")
"""The help of ``--time-limit``."""


CONTRACT_SECONDS = 30.0
"""Seconds for an exercise's contract checks as a whole, the solution's import apart. Measured on the project's
2-core machine (load average 3-5): a right part of every exercise passes them in 0.001 s (returns, batching)
to 0.16 s (the policy; the loss and the optimizer 0.05 s), so 30 s is two hundred times the slowest, for
cores many times busier, and a part that never returns is ended in half a minute, not at the 600 s default."""

REFERENCE_SECONDS_PER_STEP = 5.5 / 80_000
"""Seconds per env step of a run of the reference that uses its whole budget: 5.4 s for the 80 epochs of 1000
env steps of ``--check quick`` (two runs at once on 2 cores, load average about 2)."""

LEARNING_MULTIPLE, LEARNING_FLOOR = 20, 30.0
"""A run of the learning check may take 20 times the reference's whole budget (110 s for ``--check quick``,
340 s for ``--check essay``), and never less than 30 s (a run's graph and env, on a tiny budget)."""


class Limit(float):
    """A time limit in seconds that knows its name in a verdict (``--time-limit``, or a stage's own limit) and
    the fix it suggests."""

    def __new__(cls, seconds: float, name: str = "--time-limit", fix: str = "or raise --time-limit"):
        limit = super().__new__(cls, seconds)
        limit.name, limit.fix = name, fix
        return limit


def named(seconds: float | None) -> Limit | None:
    """``seconds`` as a :class:`Limit` (a plain number is ``--time-limit``); None stays None."""
    return seconds if seconds is None or isinstance(seconds, Limit) else Limit(seconds)


def contract_limit(time_limit: float | None) -> Limit:
    """The limit of an exercise's contract checks: :data:`CONTRACT_SECONDS`, or ``--time-limit`` if shorter."""
    if time_limit is not None and time_limit <= CONTRACT_SECONDS:
        return Limit(time_limit)
    return Limit(CONTRACT_SECONDS, "the contract checks' own limit: a right part passes them in about a second",
                 "or a call that waits for ever")


def learning_limit(time_limit: float | None, epochs: int, batch_size: int) -> Limit:
    """The limit of one run of an exercise's learning check: :data:`LEARNING_MULTIPLE` times the reference's
    time for the whole budget (``epochs`` of ``batch_size`` env steps), or ``--time-limit`` if shorter."""
    seconds = max(LEARNING_FLOOR, LEARNING_MULTIPLE * REFERENCE_SECONDS_PER_STEP * epochs * batch_size)
    if time_limit is not None and time_limit <= seconds:
        return Limit(time_limit)
    return Limit(round(seconds), f"the learning check's own limit: {LEARNING_MULTIPLE} times the reference's run "
                                 f"of this budget", "or one much slower than the reference's")


class TimeLimitExceeded(BaseException):
    """Raised in the main thread by SIGALRM when code runs past the limit of :func:`within`. Not an Exception,
    so that a user's ``except Exception`` does not swallow it."""

    def __init__(self, seconds: float):
        super().__init__(f"did not finish within {seconds:g} s")
        self.seconds = seconds


@contextlib.contextmanager
def within(seconds: float | None) -> Iterator[None]:
    """Raise :class:`TimeLimitExceeded` in the code of the block if it runs for more than ``seconds``. Only in
    the main thread of a process with ``setitimer`` (elsewhere, and with ``seconds`` None, no limit)."""
    if seconds is None or threading.current_thread() is not threading.main_thread() or \
            not hasattr(signal, "setitimer"):
        yield
        return

    def expired(signum, frame):
        raise TimeLimitExceeded(seconds)

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


@contextlib.contextmanager
def limited(seconds: float | None, what: str, code: str = "it") -> Iterator[None]:
    """:func:`within`, with a UsageError naming ``what`` (and ``code`` in the fix) when it runs past the limit."""
    from blocs.errors import UsageError

    try:
        with within(seconds):
            yield
    except TimeLimitExceeded as exc:
        raise UsageError(overdue(what, exc.seconds, code=code)) from None


def overdue(what: str, seconds: float, users: Sequence[str] = (), code: str = "it") -> str:
    """The one-line verdict for ``what`` (a run, an import...) still running at the limit (``seconds``, a
    :class:`Limit` names itself): the user code in it (``users``: labels of parts, ``user module:factory``, and
    of an env, ``env 'module:Name-v0'``; ``code`` when the user code is ``what`` itself) and the fix."""
    limit = named(seconds)
    if not users:
        return (f"{what} did not finish within {limit:g} s ({limit.name}): check {code} for a loop that never "
                f"ends, {limit.fix}")
    parts = sum(not label.startswith("env ") for label in users)
    which = (["the part" if parts == 1 else "these parts"] if parts else []) + (["the env"] * (parts < len(users)))
    return (f"{what} ({', '.join(users)}) did not finish within {limit:g} s ({limit.name}): check "
            f"{' and '.join(which)} for a loop that never ends, {limit.fix}")


def overdue_run(label: str, seed: int, seconds: float, users: Sequence[str]) -> str:
    """The verdict for the run of check ``label`` on ``seed`` that the pool ended at the limit."""
    what, limit = f"seed {seed}'s run of {label}", named(seconds)
    if users:
        return overdue(what, limit, users)
    return (f"{what} did not finish within {limit:g} s ({limit.name}) and runs no user code: the machine is "
            f"slower or busier than the limit allows, or the budget (--epochs, --batch-size) larger; raise "
            f"--time-limit")
