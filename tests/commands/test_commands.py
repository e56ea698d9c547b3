"""Commands the project prints run as printed: they name this interpreter, activated environment or not."""
import io
import os
import shlex
import subprocess
import sys
import types
from contextlib import redirect_stdout

from blocs.commands import interpreter, pip_install, python_module
from tests.helpers import ROOT


def test_python_module_names_this_interpreter_and_quotes_arguments():
    command = python_module("experiments.plot", "a folder", "--goal", "195")
    words = shlex.split(command)
    assert os.path.samefile(words[0], sys.executable)
    assert words[1:] == ["-m", "experiments.plot", "a folder", "--goal", "195"]
    assert shlex.split(pip_install("-e", ".[ray]"))[1:] == ["-m", "pip", "install", "-e", ".[ray]"]
    assert shlex.split(interpreter()) == [words[0]]


def test_a_printed_command_runs_without_an_activated_environment(tmp_path):
    """Pasted into a shell whose PATH holds no Python of this environment, it still finds the project."""
    env = {**os.environ, "PATH": "/usr/bin:/bin", "VIRTUAL_ENV": ""}
    result = subprocess.run(python_module("experiments.plot", "--help"), shell=True, cwd=ROOT, env=env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "usage:" in result.stdout


def test_the_sweeps_closing_lines_are_commands_of_this_environment():
    from experiments import sweep

    progress = types.SimpleNamespace(results={"base/seed-0": {"key": "base/seed-0", "status": "done"}},
                                     start=0.0, status=lambda: "1 done, 0 running, 0 failed of 1; elapsed 0:01")
    out = io.StringIO()
    with redirect_stdout(out):
        code = sweep.report([types.SimpleNamespace(key="base/seed-0", run_dir="tb_logs/s/base/seed-0")], progress,
                            True, "tb_logs/s")
    assert code == 0
    lines = out.getvalue().splitlines()
    plot = lines[-2].split(":", 1)[1].strip()
    board = lines[-1].strip()
    assert shlex.split(plot)[1:] == ["-m", "experiments.plot", "tb_logs/s"]
    assert os.path.samefile(shlex.split(plot)[0], sys.executable)
    program = shlex.split(board)[0]
    assert os.path.dirname(os.path.abspath(program)) == os.path.dirname(os.path.abspath(sys.executable))
    assert board.endswith("--logdir tb_logs/s --host 127.0.0.1")
