"""Running the project's CLIs as a user would: in a subprocess from the repository root (:func:`run_module`),
or, where the process boundary is not what a test is about, the same command in this process (:func:`run_cli`),
which spares the test a TensorFlow import of a few seconds."""
import contextlib
import csv
import importlib
import io
import os
import shutil
import signal
import subprocess
import sys
import traceback
import types
import warnings

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_module(module, *args, cwd=ROOT, timeout=300, env=None):
    """``python -m <module> ARGS`` in a new process: for tests of what only a process shows (signals, imports at
    start-up, the environment, exit by a user's module, locks held by another process)."""
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def without_tensorflow(module: str, prog: str) -> str:
    """``python -c`` code that runs ``module`` as ``python -m`` does (its usage line naming ``prog``) with
    TensorFlow made unimportable in that process: any import of it fails there with a traceback (the command's
    worker processes still import what they need)."""
    return (f"import runpy, sys; sys.modules['tensorflow'] = None; sys.argv[0] = {prog!r}; "
            f"runpy.run_module({module!r}, run_name='__main__')")


@contextlib.contextmanager
def signal_dispositions_kept():
    """SIGINT and SIGTERM get back the handlers they had on entry (a command may leave them ignored on its way
    out, and every process started afterwards would inherit that)."""
    saved = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for signum, handler in saved.items():
            if handler is not None and signal.getsignal(signum) != handler:
                signal.signal(signum, handler)


def run_printed(words, *more) -> subprocess.CompletedProcess:
    """A ``python -m ...`` command a command printed (split into ``words``), checked to name this interpreter
    (printed relative to the repository root when the interpreter is inside it), then run with ``more``
    arguments by :func:`run_cli`."""
    assert os.path.samefile(os.path.join(ROOT, words[0]), sys.executable) and words[1] == "-m", words
    return run_cli(words[2], *words[3:], *more)


def run_cli(module, *args, cwd=ROOT) -> subprocess.CompletedProcess:
    """``python -m <module> ARGS`` run in this process, with what :func:`run_module` would give back: the exit
    code, and stdout and stderr as text.

    The command runs what its ``__main__`` block runs (``entry(argv)``, or ``run_main(main, argv)``) with
    ``sys.argv`` and ``__main__`` as ``python -m`` sets them, in ``cwd`` (put first on ``sys.path``, as ``-m``
    does). An exception that escapes is printed to the captured stderr as a traceback and gives exit code 1, as
    it would in a process; warnings are shown on stderr under Python's default filters. Signal dispositions and
    the working directory are put back afterwards."""
    from experiments.cli.arguments import run_main

    argv = [str(a) for a in args]
    command = importlib.import_module(module)
    out, err = io.StringIO(), io.StringIO()
    saved_argv, saved_main, saved_path, saved_cwd = sys.argv, sys.modules["__main__"], list(sys.path), os.getcwd()
    main = types.ModuleType("__main__")
    main.__spec__ = command.__spec__
    cwd = os.fspath(cwd)
    modules_before = set(sys.modules)
    try:
        os.chdir(cwd)
        sys.path.insert(0, cwd)
        sys.argv, sys.modules["__main__"] = [command.__file__, *argv], main
        with signal_dispositions_kept(), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
                warnings.catch_warnings(record=True) as caught:
            warnings.resetwarnings()  # Python's own defaults, not the test runner's
            for category in (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning):
                warnings.simplefilter("ignore", category)
            try:
                code = command.entry(argv) if hasattr(command, "entry") else \
                    run_main(command.main, argv, prog=command.PROG)
            except SystemExit as exc:
                code = exc.code
                if code is not None and not isinstance(code, int):
                    print(code, file=sys.stderr)
                    code = 1
            except KeyboardInterrupt:
                raise
            except BaseException:  # noqa: B902 - what the interpreter would print on the way out
                traceback.print_exc()
                code = 1
            for w in caught:
                err.write(warnings.formatwarning(w.message, w.category, w.filename, w.lineno, w.line))
    finally:
        sys.argv, sys.modules["__main__"], sys.path[:] = saved_argv, saved_main, saved_path
        os.chdir(saved_cwd)
        if os.path.realpath(cwd) != os.path.realpath(ROOT):  # a user's module from cwd is not kept for later tests
            for name in set(sys.modules) - modules_before:
                file = getattr(sys.modules[name], "__file__", None) or ""
                if os.path.realpath(file).startswith(os.path.realpath(cwd) + os.sep):
                    del sys.modules[name]
    return subprocess.CompletedProcess([sys.executable, "-m", module, *argv], 0 if code is None else code,
                                       out.getvalue(), err.getvalue())


def assert_usage_error(result, message):
    """A finished command refused its input the project's way: exit 2 and one stderr line holding ``message``."""
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert "Traceback" not in result.stderr


def assert_run_failed(result, message):
    """A command stopped by a failure once its run had started (a NaN/Inf, the user's code): exit 3, no
    traceback, and one error line, the last on stderr (after any progress lines, and numpy's overflow warnings
    with their source line, which a process shows before it), holding ``message``."""
    assert result.returncode == 3, (result.returncode, result.stderr)
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.strip().splitlines()
             if "RuntimeWarning: " not in line and not line.startswith("  ")]
    errors = [line for line in lines if ": error: " in line]
    assert len(errors) == 1 and errors[0] == lines[-1] and message in errors[0], result.stderr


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


def assert_complete_run(run_dir, epochs):
    """A run folder of a finished run: its files, one progress row per epoch, the last checkpoint on disk."""
    import csv
    import json

    from experiments.runs import CONFIG_FILE, PROGRESS_FILE

    run_dir = os.fspath(run_dir)
    names = os.listdir(run_dir)
    assert {CONFIG_FILE, PROGRESS_FILE, "checkpoints", "console.log"} <= set(names), names
    assert any(name.startswith("events.out.tfevents") for name in names)
    with open(os.path.join(run_dir, PROGRESS_FILE), newline="") as f:
        assert [row["epoch"] for row in csv.DictReader(f)] == [str(e) for e in range(epochs)]
    with open(os.path.join(run_dir, "checkpoints", "last.json")) as f:
        last = json.load(f)
    assert last["epochs_done"] == epochs
    assert os.path.exists(os.path.join(run_dir, "checkpoints", last["checkpoint"] + ".index"))


def made_once(tmp_path_factory, name, make):
    """``(folder, value)`` where ``value = make(folder)`` (anything JSON holds) ran once in the whole test run,
    for tests that only read ``folder`` (copy it with ``shutil.copytree`` to change anything). Under
    pytest-xdist the workers share it: the first to ask makes it while the others wait for it, rather than
    each worker training the same runs again. A ``make`` that raises leaves nothing: the next test tries again."""
    import fcntl
    import json

    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # the run's own temporary folder, which holds each worker's
    folder, record = base / f"made-{name}", base / f"made-{name}.json"
    with open(base / f"made-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # held until the file is closed
        if not record.exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            try:
                value = make(folder)
            except BaseException:
                shutil.rmtree(folder, ignore_errors=True)
                raise
            record.write_text(json.dumps(value))
        return folder, json.loads(record.read_text())


def rows_done(run_dir):
    """The epochs a run folder's ``progress.csv`` holds so far (0 while it has none): what a test that stops a
    running sweep waits for."""
    try:
        with open(os.path.join(run_dir, "progress.csv"), newline="") as f:
            return len(list(csv.DictReader(f)))
    except OSError:
        return 0
