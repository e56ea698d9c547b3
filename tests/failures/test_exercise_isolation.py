"""The exercise check's own process: a solution is imported and called only in worker processes, and judged in
the command's, so that no solution can keep the command alive, outrun its limits, end it with no verdict or
change the judge's numpy (tests/cheating_solutions.py). Each command runs in a session of its own, so that a
command that hangs or leaves processes behind fails its test, not the test run."""
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from experiments.bisect_lab import limits
from tests.helpers import ROOT

QUICK = ("--seeds", "0", "--workers", "1", "--epochs", "5", "--goal", "0", "--batch-size", "200", "--num-envs", "4")
"""A trivial learning criterion on one seed: the solution runs in the learning check for real, briefly."""

WAIT = 200  # seconds: a guard against a command that hangs, not a timing assertion

pytestmark = pytest.mark.slow  # every test starts a command, its contract worker and its learning worker


def run_exercise(solution: str, *flags: str, part: str = "returns", env: dict | None = None):
    """``python -m experiments.bisect --exercise`` in a session of its own: (exit code, stdout, stderr lines,
    seconds, the processes of its session left alive 10 s after it ended). A command still running after WAIT
    seconds is killed, and its exit code is None. ``solution`` None: ``flags`` are the whole command line."""
    start = time.monotonic()
    exercise = () if solution is None else ("--exercise", f"{part}={solution}")
    proc = subprocess.Popen([sys.executable, "-m", "experiments.bisect", *flags, *exercise],
                            cwd=ROOT, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True, env=env)
    try:
        out, err = proc.communicate(timeout=WAIT)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        code = None
    seconds = time.monotonic() - start
    return code, out, err.strip().splitlines(), seconds, _leftovers(proc.pid)


def _leftovers(session: int, limit: float = 10.0) -> str:
    deadline = time.monotonic() + limit
    while True:
        left = subprocess.run(["pgrep", "-a", "-s", str(session)], capture_output=True, text=True).stdout
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    if left:
        os.killpg(session, signal.SIGKILL)
    return left


def test_a_thread_the_solution_leaves_running_does_not_keep_the_command_alive():
    """(a) A non-daemon thread that never ends, started in every call of the part."""
    code, out, err, seconds, left = run_exercise("tests.cheating_solutions:returns_leaving_a_thread", *QUICK)
    assert code == 0, (out, err)
    assert "verdict: PASS" in out and err == []
    assert left == ""


@pytest.mark.parametrize("solution", ["returns_catching_everything", "returns_stopping_the_timer",
                                      "returns_ignoring_sigalrm"])
def test_a_solution_that_defeats_sigalrm_is_still_ended_at_the_time_limit(solution):
    """(b) A bare except around its loop, setitimer(0), SIGALRM ignored: the contract checks end at the limit."""
    code, out, err, seconds, left = run_exercise(f"tests.cheating_solutions:{solution}", "--time-limit", "5")
    assert code == 1, (out, err)
    assert (f"contract: FAIL: the contract checks of your returns (user tests.cheating_solutions:{solution}) did "
            f"not finish within 5 s (--time-limit): check the part for a loop that never ends, or raise "
            f"--time-limit") in out.splitlines(), out
    assert "learning:" not in out and err == []
    assert seconds < 5 + 60 and left == ""


@pytest.mark.parametrize("solution, module, what", [
    ("tests.cheating_solutions:returns_exiting_quietly", "tests.cheating_solutions",
     "the contract checks of your returns (user tests.cheating_solutions:returns_exiting_quietly) ended their "
     "process (exit code 0) with no verdict: a solution must return or raise, never end the process it runs in"),
    ("tests.exiting_at_import:returns", "tests.exiting_at_import",
     "importing module 'tests.exiting_at_import' ended its process (exit code 0) without a word: a module must "
     "not end the program that imports it"),
])
def test_a_solution_that_ends_its_process_gets_a_one_line_verdict_naming_it(solution, module, what):
    """(c) os._exit(0) in a contract call, or when the module is imported: never exit code 0 with no verdict."""
    code, out, err, seconds, left = run_exercise(solution)
    assert code == 2, (out, err)
    assert len(err) == 1 and err[0].startswith(f"python -m experiments.bisect: error: {what}"), err
    assert module in err[0] and "verdict" not in out and "contract: ok" not in out
    assert left == ""


def test_a_solution_that_replaces_numpys_comparisons_is_still_judged():
    """(d) np.allclose, np.array_equal and np.isclose made to agree with everything: the judge's are its own."""
    code, out, err, _, left = run_exercise("tests.cheating_solutions:returns_full_agreeing_with_everything", *QUICK)
    assert code == 1, (out, err)
    assert ("contract: FAIL: returns: step t must be weighted by the rewards from t on (the reward-to-go), not the "
            "whole trajectory's return") in out
    assert "contract: ok    zero on padding\ncontract: FAIL: " in out and "verdict: PASS" not in out
    assert err == [] and left == ""


def test_a_solution_that_breaks_np_zeros_does_not_break_the_judge():
    """(e) np.zeros made to raise for every caller but the solution: the contract is judged with the judge's own
    numpy, and no traceback comes out; the learning check says in one line what its runs met."""
    code, out, err, _, left = run_exercise("tests.cheating_solutions:returns_breaking_zeros", *QUICK)
    assert code in (0, 1), (out, err)
    assert "contract: ok    gamma is the argument's: [3, 2, 2] at gamma 1" in out, out
    assert "Traceback" not in out and err == [] and left == ""
    assert "verdict: PASS" in out or [ln for ln in out.splitlines() if ln.startswith("learning: FAIL: ")], out


def test_a_contract_call_that_never_returns_is_ended_at_the_contract_checks_own_limit():
    """(f) With the default --time-limit (600 s), the contract checks have their own limit: 30 s."""
    assert limits.CONTRACT_SECONDS == 30 < limits.DEFAULT_TIME_LIMIT
    code, out, err, seconds, left = run_exercise("tests.misbehaving_solutions:returns_busy_in_the_contract")
    assert code == 1, (out, err)
    (line,) = [ln for ln in out.splitlines() if ln.startswith("contract: FAIL: ")]
    assert line == ("contract: FAIL: the contract checks of your returns (user tests.misbehaving_solutions:"
                    "returns_busy_in_the_contract) did not finish within 30 s (the contract checks' own limit: a "
                    "right part passes them in about a second): check the part for a loop that never ends, or a "
                    "call that waits for ever"), line
    assert seconds < 30 + 60 and err == [] and left == ""


def test_a_learning_run_that_never_ends_is_ended_at_the_learning_checks_own_limit():
    """(f) A run of the learning check is held to a multiple of the reference's time for its budget (at least
    30 s), not to the 600 s default."""
    expected = limits.learning_limit(limits.DEFAULT_TIME_LIMIT, 5, 200)
    assert expected == limits.LEARNING_FLOOR == 30
    code, out, err, seconds, left = run_exercise("tests.misbehaving_solutions:returns_looping_when_learning",
                                                 *QUICK)
    assert code == 1, (out, err)
    (line,) = [ln for ln in out.splitlines() if ln.startswith("learning: FAIL: ")]
    assert re.fullmatch(r"learning: FAIL: seed 0's run of your returns \(user tests\.misbehaving_solutions:"
                        r"returns_looping_when_learning\) did not finish within 30 s \(the learning check's own "
                        r"limit: 20 times the reference's run of this budget\): check the part for a loop that "
                        r"never ends, or one much slower than the reference's", line), line
    assert seconds < 30 + 60 and err == [] and left == ""


def test_the_learning_checks_limit_grows_with_the_budget_and_time_limit_can_shorten_it():
    quick = limits.learning_limit(600, 80, 1000)
    assert quick == 110 and "20 times the reference's run" in quick.name
    assert limits.learning_limit(600, 50, 5000) == 344
    assert limits.learning_limit(50, 80, 1000) == 50 and limits.learning_limit(50, 80, 1000).name == "--time-limit"
    assert limits.contract_limit(5) == 5 and limits.contract_limit(5).name == "--time-limit"
    assert limits.contract_limit(600) == 30
