"""Running the project's CLIs as a user would: a subprocess from the repository root."""
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_module(module, *args, cwd=ROOT, timeout=300, env=None):
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def assert_usage_error(result, message):
    """A finished command refused its input the project's way: exit 2 and one stderr line holding ``message``."""
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert "Traceback" not in result.stderr


def free_port():
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def snapshot(folder):
    """{relative path: bytes} of every file under ``folder``, to prove a command changed nothing."""
    folder = os.fspath(folder)
    files = {}
    for root, _, names in os.walk(folder):
        for name in names:
            path = os.path.join(root, name)
            with open(path, "rb") as f:
                files[os.path.relpath(path, folder)] = f.read()
    return files


def deterministic_rows(progress_csv, timing=("seconds", "time_sampling", "time_weights", "time_update")):
    """The rows of a ``progress.csv`` without its wall-clock columns: what the same seed must reproduce."""
    import csv
    with open(progress_csv, newline="") as f:
        return [{k: v for k, v in row.items() if k not in timing} for row in csv.DictReader(f)]
