"""``--time-limit`` of the bisect and the exercises: user code that never returns (a part, a solution, a module
at import) ends the command with one line naming it and the limit, instead of hanging it; the worker processes
go with it. The commands run in processes of their own: a hang must end the command, not the test run."""
import os
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from experiments import bisect
from experiments.bisect_lab import limits
from tests.helpers import ROOT, run_module

QUICK = ("--seeds", "0,1", "--workers", "2", "--epochs", "5", "--goal", "0", "--batch-size", "200",
         "--num-envs", "4")
"""A trivial criterion on two seeds, one worker each: both runs of a check stuck at once."""

LIMIT = 5
WAIT_LIMIT = 300  # seconds: a guard against a hung command, not a timing assertion


def overdue_line(what: str, label: str, code: str = "the part") -> str:
    return (rf"{what} \({re.escape(label)}\) did not finish within {LIMIT} s \(--time-limit\): check {code} for a "
            rf"loop that never ends, or raise --time-limit")


class Command:
    """``python -m experiments.bisect ARGS`` in a session of its own, with the time each stdout line came."""

    def __init__(self, *args):
        self.started = time.monotonic()
        self.proc = subprocess.Popen([sys.executable, "-m", "experiments.bisect", *args], cwd=ROOT, text=True,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})  # each line as it is printed
        self.lines: list[tuple[float, str]] = []
        self.err: list[str] = []
        self._readers = [threading.Thread(target=self._read, daemon=True),
                         threading.Thread(target=lambda: self.err.extend(self.proc.stderr), daemon=True)]
        for reader in self._readers:
            reader.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append((time.monotonic(), line.rstrip("\n")))

    def finish(self) -> tuple[int, list[str]]:
        """(exit code, stderr lines); the command is killed if it is still running after WAIT_LIMIT."""
        try:
            self.proc.wait(timeout=WAIT_LIMIT)
        finally:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self.ended = time.monotonic()
        for reader in self._readers:
            reader.join(timeout=10)
        return self.proc.returncode, "".join(self.err).strip().splitlines()

    def since(self, start_of_line: str) -> float:
        """Seconds from the stdout line starting with ``start_of_line`` to the command's end."""
        return self.ended - next(t for t, line in self.lines if line.startswith(start_of_line))

    def out(self) -> str:
        return "\n".join(line for _, line in self.lines)

    def leftovers(self, limit: float = 20.0) -> str:
        """The processes of its session still alive ``limit`` s after it ended (multiprocessing's resource
        tracker ends once its pipe closes); they are killed."""
        deadline = time.monotonic() + limit
        while True:
            left = subprocess.run(["pgrep", "-a", "-s", str(self.proc.pid)], capture_output=True, text=True).stdout
            if not left or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        if left:
            os.killpg(self.proc.pid, signal.SIGKILL)
        return left


@pytest.mark.slow  # the command and its two workers each import TensorFlow
@pytest.mark.parametrize("part", ["sleeping_returns", "busy_returns"])
def test_a_part_that_never_returns_is_named_at_the_time_limit_and_its_workers_end(part):
    command = Command(*QUICK, "--order", "returns", "--part", f"returns=tests.user_parts:{part}",
                      "--time-limit", str(LIMIT))
    code, err = command.finish()
    assert code == 2, (command.out(), err)
    assert len(err) == 1, err
    assert re.fullmatch(r"python -m experiments\.bisect: error: " + overdue_line(
        r"seed [01]'s run of \+ returns", f"user tests.user_parts:{part}"), err[0]), err[0]
    assert "[0/1] reference alone" in command.out()  # the reference passed first, in the same workers
    # Both runs of the check started when the reference's ended: the command ends at the limit, not later.
    assert command.since("[0/1] reference alone") < LIMIT + 30, command.lines
    assert command.leftovers() == ""


@pytest.mark.slow  # the command and its worker each import TensorFlow
def test_an_env_that_never_returns_from_a_step_is_named_at_the_time_limit():
    command = Command("--seeds", "0", *QUICK[4:], "--env", "tests.envs:HangingStep-v0", "--order", "returns",
                      "--time-limit", str(LIMIT))
    code, err = command.finish()
    assert code == 2, (command.out(), err)
    assert err == ["python -m experiments.bisect: error: seed 0's run of reference alone (env "
                   "'tests.envs:HangingStep-v0') did not finish within 5 s (--time-limit): check the env for a loop "
                   "that never ends, or raise --time-limit"]
    assert command.leftovers() == ""


def test_the_verdict_names_the_user_code_of_the_run_and_the_fix():
    assert limits.overdue_run("+ loss", 1, 7, ["user a:loss", "user b:returns", "env 'm:E-v0'"]) == (
        "seed 1's run of + loss (user a:loss, user b:returns, env 'm:E-v0') did not finish within 7 s "
        "(--time-limit): check these parts and the env for a loop that never ends, or raise --time-limit")
    assert limits.overdue_run("+ loss", 1, 7.5, []) == (
        "seed 1's run of + loss did not finish within 7.5 s (--time-limit) and runs no user code: the machine is "
        "slower or busier than the limit allows, or the budget (--epochs, --batch-size) larger; raise --time-limit")


@pytest.mark.slow  # the command and its two workers each import TensorFlow
def test_a_solution_that_loops_only_in_the_learning_check_fails_it_at_the_time_limit():
    command = Command(*QUICK, "--exercise", "returns=tests.misbehaving_solutions:returns_looping_when_learning",
                      "--time-limit", str(LIMIT))
    code, err = command.finish()
    assert code == 1, (command.out(), err)
    out = command.out()
    assert "contract: ok    gamma is the argument's: [3, 2, 2] at gamma 1" in out  # its contract holds
    (line,) = [ln for ln in out.splitlines() if ln.startswith("learning: FAIL: ")]
    assert re.fullmatch("learning: FAIL: " + overdue_line(
        r"seed [01]'s run of your returns", "user tests.misbehaving_solutions:returns_looping_when_learning"), line)
    assert command.since("learning: your returns alone in the reference") < LIMIT + 60, command.lines
    assert err == [] and command.leftovers() == ""


@pytest.mark.slow  # a command of its own, waiting out the limit
def test_a_solution_that_never_returns_in_the_contract_checks_fails_them_at_the_time_limit():
    """The contract checks run in the command's own process: the limit stops a busy loop there too."""
    command = Command("--exercise", "returns=tests.misbehaving_solutions:returns_busy_in_the_contract",
                      "--time-limit", str(LIMIT))
    code, err = command.finish()
    assert code == 1, (command.out(), err)
    assert re.fullmatch("contract: FAIL: " + overdue_line(
        "the contract checks of your returns", "user tests.misbehaving_solutions:returns_busy_in_the_contract"),
        command.out().splitlines()[1])
    assert command.since("exercise returns") < LIMIT + 20, command.lines
    assert err == [] and command.leftovers() == ""


@pytest.mark.slow  # a command of its own for each, waiting out the limit
@pytest.mark.parametrize("flags, message", [
    (("--part", "returns=tests.hanging_module:returns"),
     "importing module 'tests.hanging_module' did not finish within 5 s (--time-limit): check the module for a"),
    (("--exercise", "returns=tests.hanging_module:returns"),
     "importing module 'tests.hanging_module' did not finish within 5 s (--time-limit): check the module for a"),
    (("--env", "tests.hanging_module:Hanging-v0"),
     "making the env 'tests.hanging_module:Hanging-v0' did not finish within 5 s (--time-limit): check the env "
     "for a loop"),
])
def test_a_user_module_that_never_finishes_its_import_is_named(flags, message):
    start = time.monotonic()
    result = run_module("experiments.bisect", *flags, "--time-limit", str(LIMIT), timeout=WAIT_LIMIT)
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"python -m experiments.bisect: error: {message}"), line
    assert line.endswith("that never ends, or raise --time-limit"), line
    assert time.monotonic() - start < LIMIT + 60


def test_the_default_limit_is_the_documented_one_and_leaves_a_normal_run_alone():
    """A normal run of a check takes seconds (docs/debugging.md gives the measurements behind the default)."""
    assert bisect.build_parser().parse_args([]).time_limit == limits.DEFAULT_TIME_LIMIT == 600
    help_text = bisect.build_parser().format_help()
    assert "--time-limit SECONDS" in help_text and "default: 600" in " ".join(help_text.split())
