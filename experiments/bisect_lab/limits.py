"""The time limit on user code (``--time-limit``): a part or an exercise's solution that never returns ends the
bisect with one line naming it, instead of hanging it with no word.

- A run of a check (one seed, in a worker process) is given the limit by the pool, which kills its worker
  past it and starts another (:meth:`experiments.runs.workers.WorkerPool.submit_within`).
- User code called in the command's own process (importing a user's module, making the env, the exercises'
  contract checks) is interrupted there by SIGALRM (:func:`within`): Python code stops at once, wherever it
  is looping or sleeping; a single call into native code (one TensorFlow op) is only stopped once it returns.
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
    """The one-line verdict for ``what`` (a run, an import...) still running at the limit: the user code in it
    (``users``: labels of parts, ``user module:factory``, and of an env, ``env 'module:Name-v0'``; ``code``
    when the user code is ``what`` itself) and the fix."""
    if not users:
        return (f"{what} did not finish within {seconds:g} s (--time-limit): check {code} for a loop that never "
                f"ends, or raise --time-limit")
    parts = sum(not label.startswith("env ") for label in users)
    which = (["the part" if parts == 1 else "these parts"] if parts else []) + (["the env"] * (parts < len(users)))
    return (f"{what} ({', '.join(users)}) did not finish within {seconds:g} s (--time-limit): check "
            f"{' and '.join(which)} for a loop that never ends, or raise --time-limit")


def overdue_run(label: str, seed: int, seconds: float, users: Sequence[str]) -> str:
    """The verdict for the run of check ``label`` on ``seed`` that the pool ended at the limit."""
    what = f"seed {seed}'s run of {label}"
    if users:
        return overdue(what, seconds, users)
    return (f"{what} did not finish within {seconds:g} s (--time-limit) and runs no user code: the machine is "
            f"slower or busier than the limit allows, or the budget (--epochs, --batch-size) larger; raise "
            f"--time-limit")
