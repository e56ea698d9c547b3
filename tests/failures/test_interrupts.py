"""A KeyboardInterrupt is a stop only when a signal raised it: the project's handlers raise a marked one
(blocs.errors.SignalInterrupt), and a plain one caught around user code is that code's own raise, its failure.
Where no command set the handlers up (Python's own SIGINT handler, as in a library call), a plain one may be a
Ctrl-C and is let through as one. The commands' own tests are in test_user_baseline.py, test_bad_run_folders.py,
test_bisect.py, test_exercises.py and test_bad_input.py."""
import os
import signal
import threading

import pytest

from blocs.errors import SignalInterrupt, UserCodeError, marks_interrupts, stopped_by_signal, user_failure
from experiments.cli import stopping
from tests import misbehaving_solutions


@marks_interrupts
def _marked(signum, frame):
    raise SignalInterrupt


def _in_a_thread(function):
    """What ``function()`` returns or raises, called in another thread."""
    outcome = {}

    def run():
        try:
            outcome["value"] = function()
        except BaseException as exc:  # noqa: B902 - handed back to the test
            outcome["error"] = exc

    thread = threading.Thread(target=run)
    thread.start()
    thread.join()
    return outcome


@pytest.fixture
def sigint():
    """Set SIGINT's handler for the test; the one before is put back."""
    before = signal.getsignal(signal.SIGINT)
    yield lambda handler: signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGINT, before)


def test_marked_interrupts_are_stops_and_sigterm_is_one_of_them():
    assert stopped_by_signal(SignalInterrupt()) and stopped_by_signal(stopping.Stopped())
    assert issubclass(stopping.Stopped, SignalInterrupt) and stopping.Stopped.signum == signal.SIGTERM
    assert not stopped_by_signal(ValueError()) and not stopped_by_signal(SystemExit(0))


@pytest.mark.parametrize("handler, stop", [(signal.default_int_handler, True), (_marked, False),
                                           (signal.SIG_IGN, False), (signal.SIG_DFL, False)])
def test_a_plain_interrupt_is_a_stop_only_where_a_signal_could_have_raised_it(sigint, handler, stop):
    sigint(handler)
    assert stopped_by_signal(KeyboardInterrupt()) is stop
    assert _in_a_thread(lambda: stopped_by_signal(KeyboardInterrupt())) == {"value": False}  # no signal there


def test_user_failure_names_the_codes_own_interrupt_and_lets_a_stop_through(sigint):
    sigint(_marked)
    error = user_failure("env 'X-v0'", "step()", KeyboardInterrupt("mine"))
    assert isinstance(error, UserCodeError) and str(error) == "env 'X-v0': step() raised KeyboardInterrupt: mine"
    stop = SignalInterrupt()
    with pytest.raises(SignalInterrupt) as raised:
        user_failure("env 'X-v0'", "step()", stop)
    assert raised.value is stop


def test_in_a_library_call_an_interrupt_is_taken_for_a_ctrl_c_unless_it_came_in_another_thread(sigint):
    """Python's own handler: the contract checks (in this thread) let a solution's KeyboardInterrupt through, as
    a Ctrl-C would be; in a thread no signal raises, so it is the solution's failure."""
    from experiments.bisect_lab import contracts

    sigint(signal.default_int_handler)
    with pytest.raises(KeyboardInterrupt):
        contracts.check_contract("returns", misbehaving_solutions.returns_interrupting)
    outcome = _in_a_thread(lambda: contracts.check_contract("returns", misbehaving_solutions.returns_interrupting))
    assert isinstance(outcome["error"], contracts.ContractFailure), outcome
    assert "raised KeyboardInterrupt: stop here" in str(outcome["error"])


def test_a_command_marks_sigint_while_it_runs_and_gives_the_handler_back(sigint, capsys):
    sigint(signal.default_int_handler)
    seen = {}

    def main(argv):
        seen["handler"] = signal.getsignal(signal.SIGINT)
        try:
            os.kill(os.getpid(), signal.SIGINT)  # a real Ctrl-C, in the middle of the command
        except KeyboardInterrupt as exc:
            seen["raised"] = exc
            raise
        return 0

    assert stopping.entry(main, [], "prog", "stopped by {signal}") == 130
    assert getattr(seen["handler"], "marks_interrupts", False)
    assert isinstance(seen["raised"], SignalInterrupt)
    assert capsys.readouterr().err.strip() == "prog: stopped by SIGINT"
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN  # left so until the process exits, as before


def test_a_finished_command_gives_sigint_its_handler_back(sigint):
    sigint(signal.default_int_handler)
    assert stopping.entry(lambda argv: 0, [], "prog", "") == 0
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_the_handlers_of_stop_signals_and_of_the_workers_are_marked():
    from experiments.runs.workers import _interrupt_once

    assert getattr(_interrupt_once, "marks_interrupts", False)
    with stopping.StopSignals():
        assert getattr(signal.getsignal(signal.SIGINT), "marks_interrupts", False)
        assert getattr(signal.getsignal(signal.SIGTERM), "marks_interrupts", False)


def test_a_command_started_with_sigint_ignored_keeps_ignoring_it(sigint):
    """As a shell starts a background job: the command does not take SIGINT back."""
    sigint(signal.SIG_IGN)
    seen = {}

    def main(argv):
        seen["handler"] = signal.getsignal(signal.SIGINT)
        return 0

    assert stopping.entry(main, [], "prog", "") == 0
    assert seen["handler"] is signal.SIG_IGN and signal.getsignal(signal.SIGINT) is signal.SIG_IGN
