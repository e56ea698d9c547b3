"""Solutions that fail in odd ways still get a one-line verdict naming the part, the exit code the docs give
(docs/exercises.md, "Exit codes") and no traceback, and the command ends: a BaseException of their own or
GeneratorExit, an exception whose ``__str__`` raises, a thread that raises, a closed stdout. Each fault is
met at import, in a contract call and in the learning check (of ``--exercise`` and of ``--part``). The
solutions are modules of a folder of the learner's own (``tmp_path``, on PYTHONPATH)."""
import os
import textwrap

import pytest

from tests.failures.test_exercise_isolation import QUICK, run_exercise

pytestmark = pytest.mark.slow  # every test starts a command and its workers

FAULTS = {
    "own": ("class OwnBase(BaseException):\n    pass\n", "OwnBase('off the books')", "OwnBase: off the books"),
    "generator_exit": ("", "GeneratorExit('closed')", "GeneratorExit: closed"),
    "unprintable": ("class Unprintable(Exception):\n    def __str__(self):\n        raise RuntimeError('no')\n\n"
                    "    __repr__ = __str__\n", "Unprintable()", "Unprintable (its message could not be printed)"),
}
"""Fault -> (its definitions, the expression raised, how a verdict names it)."""

WHEN = {
    "import": "raise {raised}\n",
    "contract": "def returns(rew, mask, gamma):\n    raise {raised}\n",
    "learning": "def returns(rew, mask, gamma):\n    if rew.shape[0] > 2:  # a batch of the learning check\n"
                "        raise {raised}\n    return right(rew, mask, gamma)\n",
}


def _solution(folder, name: str, body: str) -> dict:
    """Module ``name`` in ``folder``, with ``right`` (the right returns) in reach; the env that finds it."""
    folder.joinpath(f"{name}.py").write_text("from tests.exercise_solutions import returns as right\n\n" + body)
    return {**os.environ, "PYTHONPATH": str(folder)}


def _clean(err, left):
    assert err == [] and left == "", (err, left)


@pytest.mark.parametrize("fault", FAULTS)
@pytest.mark.parametrize("when", WHEN)
def test_an_odd_exception_fails_the_stage_it_is_raised_in_in_one_line(tmp_path, fault, when):
    definitions, raised, named = FAULTS[fault]
    env = _solution(tmp_path, "odd", definitions + WHEN[when].format(raised=raised))
    code, out, err, _, left = run_exercise("odd:returns", *QUICK, env=env)
    assert "Traceback" not in out + "".join(err), (out, err)
    if when == "import":
        assert code == 2 and "verdict" not in out, (code, out, err)
        assert err == [f"python -m experiments.bisect: error: cannot import module 'odd' ({named}); check that it "
                       f"is importable from the current directory"], err
        assert left == ""
        return
    assert code == 1, (code, out, err)
    expected = {"contract": f"contract: FAIL: returns(rew, mask, gamma=0.5) raised {named}",
                "learning": f"learning: FAIL: part 'returns': raised {named} (user odd:returns)"}[when]
    assert expected in out.splitlines(), out
    _clean(err, left)


@pytest.mark.parametrize("fault", ["own", "generator_exit"])
def test_an_odd_exception_in_a_part_of_the_bisect_names_the_part(tmp_path, fault):
    definitions, raised, named = FAULTS[fault]
    env = _solution(tmp_path, "odd", definitions + WHEN["learning"].format(raised=raised))
    code, out, err, _, left = run_exercise(None, *QUICK, "--order", "returns", "--part", "returns=odd:returns",
                                           env=env)
    assert code == 2, (code, out, err)
    assert err == [f"python -m experiments.bisect: error: part 'returns': raised {named} (user odd:returns)"], err
    assert "Traceback" not in out and left == ""


THREAD = ("import threading\n\n\ndef _fail():\n    raise ValueError('from a thread')\n\n\n"
          "def _thread():\n    thread = threading.Thread(target=_fail)\n    thread.start()\n    thread.join()\n\n\n")


@pytest.mark.parametrize("when, line", [
    ("import", "contract: FAIL: a thread that your returns started raised ValueError: from a thread; what a part's "
               "threads raise is the part's failure"),
    ("contract", "contract: FAIL: a thread that your returns started raised ValueError: from a thread; what a "
                 "part's threads raise is the part's failure"),
    ("learning", "learning: FAIL: a thread that user code started (user threads:returns) raised ValueError: from a "
                 "thread during the run; what a part's threads raise is the part's failure"),
])
def test_a_thread_that_raises_fails_the_part_in_one_line_not_a_traceback(tmp_path, when, line):
    body = {"import": "_thread()\nreturns = right\n",
            "contract": "def returns(rew, mask, gamma):\n    _thread()\n    return right(rew, mask, gamma)\n",
            "learning": "def returns(rew, mask, gamma):\n    if rew.shape[0] > 2:\n        _thread()\n"
                        "    return right(rew, mask, gamma)\n"}[when]
    code, out, err, _, left = run_exercise("threads:returns", *QUICK, env=_solution(tmp_path, "threads", THREAD + body))
    assert code == 1, (code, out, err)
    assert line in out.splitlines(), out
    _clean(err, left)


@pytest.mark.parametrize("at_import, in_call", [("sys.stdout.close()", "os.close(1)"),
                                                ("os.close(1)", "sys.stdout.close()")])
def test_a_solution_that_closes_its_stdout_or_leaves_a_thread_is_still_judged_and_the_command_ends(
        tmp_path, at_import, in_call):
    """A right part whose module closes its process's stdout (sys.stdout, or file descriptor 1) and starts a
    thread that never ends, and whose calls close it again: its process is not the command's."""
    body = textwrap.dedent(f"""
        import os
        import sys
        import threading
        import time

        {at_import}
        threading.Thread(target=lambda: time.sleep(10_000), daemon=False).start()


        def returns(rew, mask, gamma):
            try:
                {in_call}
            except OSError:  # fd 1 closed already
                pass
            return right(rew, mask, gamma)
        """)
    code, out, err, _, left = run_exercise("rude:returns", *QUICK, env=_solution(tmp_path, "rude", body))
    assert code == 0, (code, out, err)
    assert "verdict: PASS" in out
    _clean(err, left)


RUDE_AT_IMPORT = {
    "stdout": "import sys\n\nsys.stdout.close()\n",
    "fd 1": "import os\n\nos.close(1)\n",
    "thread": "import threading\nimport time\n\n"
              "threading.Thread(target=lambda: time.sleep(10_000), daemon=False).start()\n",
}
"""A module that, at import, closes its process's stdout (sys.stdout, or file descriptor 1) or starts a thread
that never ends."""


@pytest.mark.parametrize("rude", RUDE_AT_IMPORT)
def test_a_part_whose_module_closes_stdout_or_leaves_a_thread_at_import_is_bisected_and_the_command_ends(
        tmp_path, rude):
    """Its module is imported in the bisect's workers only, never in the command's process."""
    env = _solution(tmp_path, "rude", RUDE_AT_IMPORT[rude] + "\nreturns = right\n")
    code, out, err, _, left = run_exercise(None, *QUICK, "--order", "returns", "--part", "returns=rude:returns",
                                           env=env)
    assert code == 0, (code, out, err)
    assert [ln for ln in out.splitlines() if ln.startswith("verdict")] == ["verdict: all parts pass."], out
    _clean(err, left)


@pytest.mark.parametrize("module, body, message", [
    ("threads", THREAD + "_thread()\nreturns = right\n",
     "a thread that module 'threads' started at import raised ValueError: from a thread; what a part's threads "
     "raise is the part's failure"),
    ("ending", "import os\n\nos._exit(0)\n",
     "importing module 'ending' ended its process (exit code 0) without a word: a module must not end the program "
     "that imports it (os._exit, a crash in native code)"),
])
def test_a_part_whose_module_fails_in_its_own_process_at_import_is_refused_in_one_line(tmp_path, module, body,
                                                                                        message):
    env = _solution(tmp_path, module, body)
    code, out, err, _, left = run_exercise(None, *QUICK, "--order", "returns", "--part", f"returns={module}:returns",
                                           env=env)
    assert code == 2, (code, out, err)
    assert err == [f"python -m experiments.bisect: error: {message}"], err
    assert "verdict" not in out and "Traceback" not in out and left == ""
