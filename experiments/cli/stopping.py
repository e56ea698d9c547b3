"""How every command stops: Ctrl-C (SIGINT) and SIGTERM, one mechanism.

- :func:`entry` runs a command's ``main``: a UsageError is one line and exit code 2
  (:func:`experiments.cli.arguments.run_main`); SIGINT or SIGTERM ends it with one line, ``<prog>: <stopped>``, and exit
  code 130 or 143, and no later signal can cut that line short. Every ``python -m experiments.<tool>``
  enters through it.
- :class:`StopSignals`, inside a command, turns the first signal into a request that the command polls
  between steps (training stops after its last completed epoch); a second one stops at once
  (KeyboardInterrupt), but only while ``armed``.
- A worker process of :mod:`experiments.runs.workers` takes Ctrl-C only during a job, as KeyboardInterrupt.

Every KeyboardInterrupt these handlers raise is a :class:`blocs.errors.SignalInterrupt`; the places that call
user code (a plug-in baseline, an env, a bisect part, an exercise) take a plain one for that code's own
``raise KeyboardInterrupt``, a failure of the code, not a stop (:func:`blocs.errors.stopped_by_signal`).
"""
from __future__ import annotations

import signal
import sys
from typing import Callable

from blocs.errors import SignalInterrupt, marks_interrupts

STOP_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}
"""128 + the signal's number, as a shell reports a process stopped by it."""


class Stopped(SignalInterrupt):
    """SIGTERM where nothing has taken the signals over (SIGINT raises a SignalInterrupt)."""

    signum = signal.SIGTERM


@marks_interrupts
def _raise_stopped(signum, frame) -> None:
    raise Stopped


@marks_interrupts
def _raise_interrupt(signum, frame) -> None:
    raise SignalInterrupt


def signal_name(signum: int | None) -> str:
    return signal.Signals(signum).name if signum is not None else "SIGINT"


class StopSignals:
    """While active, SIGINT and SIGTERM ask the command to stop after its current step; a second one
    stops at once (KeyboardInterrupt), but only while ``armed``: during the report after it, further signals
    change nothing. Any signal after the second is ignored, so a burst of them ends the same way as two.
    Called with no argument, it answers whether a stop was asked."""

    ignore_after_stop = False
    """Set by :func:`entry` for the command it runs: once a stop was asked, further signals are ignored
    until the process has exited, instead of the previous handlers coming back (a late Ctrl-C would end the
    exit with a traceback or kill it by signal)."""

    def __init__(self):
        self.signum: int | None = None
        self.armed = False
        self._raised = False
        self._previous = {}

    @marks_interrupts
    def _handle(self, signum, frame) -> None:
        if self.signum is None:
            self.signum = signum
        elif self.armed and not self._raised:
            self._raised = True
            raise SignalInterrupt

    def __call__(self) -> bool:
        return self.signum is not None

    def __enter__(self) -> "StopSignals":
        for signum in STOP_EXIT:
            self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, signal.SIG_IGN if self.signum is not None and self.ignore_after_stop else handler)

    def raise_if_asked(self) -> None:
        """End the command now if a stop was asked: the exception :func:`entry` reports in one line (for a
        command that stops between its steps without saving anything)."""
        if self.signum is not None:
            raise Stopped if self.signum == signal.SIGTERM else SignalInterrupt

    @property
    def name(self) -> str:
        return signal_name(self.signum)

    @property
    def exit_code(self) -> int:
        return STOP_EXIT.get(self.signum, 130)


def entry(main: Callable[[list[str] | None], int], argv: list[str] | None, prog: str, stopped: str) -> int:
    """Run ``main(argv)`` as the command ``prog``. Stopped by a signal it did not take over, it prints
    ``<prog>: <stopped>`` (``{signal}`` in ``stopped`` becomes the signal's name) and returns 130 or 143.
    Both signals raise a :class:`blocs.errors.SignalInterrupt` meanwhile (SIGTERM: :class:`Stopped`); SIGINT
    only if it was Python's default handler's (an ignored SIGINT stays ignored)."""
    from experiments.cli.arguments import run_main

    ignoring, StopSignals.ignore_after_stop = StopSignals.ignore_after_stop, True
    previous = {signal.SIGTERM: signal.signal(signal.SIGTERM, _raise_stopped)}
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not where SIGINT is ignored (nohup, &)
        previous[signal.SIGINT] = signal.signal(signal.SIGINT, _raise_interrupt)
    try:
        return run_main(main, argv, prog=prog)
    except KeyboardInterrupt as exc:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second signal cannot interrupt this message
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signum = getattr(exc, "signum", signal.SIGINT)
        print(f"\n{prog}: {stopped.format(signal=signal_name(signum))}", file=sys.stderr)
        return STOP_EXIT[signum]
    finally:
        StopSignals.ignore_after_stop = ignoring  # for this command only, not for later callers in this process
        for signum, ours in ((signal.SIGTERM, _raise_stopped), (signal.SIGINT, _raise_interrupt)):
            if signum in previous and signal.getsignal(signum) is ours:  # not a stop's SIG_IGN
                signal.signal(signum, previous[signum])
