"""The in-process runner of the tests (``tests.helpers.run_cli``) answers as the command's own process does."""
import pytest

from tests.helpers import run_cli, run_module


@pytest.mark.parametrize("args", [
    ("experiments.play", "nowhere/ck"),                   # a refused input: exit 2, one line
    ("experiments.plot", "--help"),                      # argparse's own exit 0
    ("experiments.sweep", "--seeds", "1-"),              # argparse's exit 2 with its usage lines
    ("experiments.train", "--epochs", "0", "--bogus"),
])
def test_in_process_runs_give_the_subprocess_answer(args):
    inside, outside = run_cli(*args), run_module(*args)
    assert (inside.returncode, inside.stdout, inside.stderr) == (outside.returncode, outside.stdout, outside.stderr)


def test_an_escaping_exception_is_a_traceback_and_exit_1(monkeypatch):
    from experiments import plot

    def broken(argv):
        raise RuntimeError("boom")

    monkeypatch.setattr(plot, "main", broken)
    result = run_cli("experiments.plot", "x")
    assert result.returncode == 1
    assert result.stderr.startswith("Traceback") and result.stderr.rstrip().endswith("RuntimeError: boom")
