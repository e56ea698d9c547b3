"""Shared fixtures: small configs and agents on CartPole."""
import signal

import pytest

from blocs.config import Config

# The tests stop the commands they start with SIGINT, as Ctrl-C in a terminal would. A test run started in
# the background (`make test &`, some CI runners) begins with SIGINT ignored, and its children would inherit
# that and never see the signal: give this process (and so every child) the default disposition back.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_collection_modifyitems(config, items):
    """The slow tests first (the order is otherwise kept): the two workers then share them out early, and the
    many short tests fill in the end, instead of one long test running alone at the end."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.fixture(scope="session", autouse=True)
def _thread_pool_as_a_command_makes_it():
    """TensorFlow sizes its CPU thread pool from the first session of a process: make that session as a
    command makes its agent's (``tf_threads=1``), so a run in this process has the numbers of a run in its own."""
    from experiments.runs.workers import first_session_as_a_command

    first_session_as_a_command()


@pytest.fixture(autouse=True)
def _signal_dispositions_are_kept():
    """A test that runs a command in-process may leave SIGINT or SIGTERM ignored (as the command does on its way
    out); the later tests of this worker, and the commands they start, must still see both signals."""
    from tests.helpers import signal_dispositions_kept

    with signal_dispositions_kept():
        yield


@pytest.fixture(scope="session")
def pool():
    """The bisect's worker processes, shared by every test of this test process that runs checks on them: their
    start (TensorFlow's import) is paid once per test process. Under pytest-xdist each test process gets its
    share of the CPUs (one each on 2 cores with 2 test workers), so the processes never outnumber the cores."""
    import os

    from experiments.bisect_lab import engine

    test_workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    with engine.worker_pool(max(1, (os.cpu_count() or 1) // test_workers)) as executor:
        yield executor


@pytest.fixture
def small_config():
    return Config(name="test", env_id="CartPole-v0", epochs=3, batch_size=400, num_envs=4, seed=7,
                  hidden_sizes=(8,), histogram_every=1)


@pytest.fixture(scope="session")
def finished_run(tmp_path_factory):
    """A run folder written by ``experiments.train`` (in-process): 3 short epochs, done, made once for every test
    of the run. Do not modify it: copy it (``shutil.copytree``) to change anything."""
    from tests.helpers import made_once, run_cli

    def make(logdir):
        result = run_cli("experiments.train", "--epochs", "3", "--batch-size", "300", "--num-envs", "4",
                         "--hidden", "8", "--logdir", str(logdir), "--run-name", "done")
        assert result.returncode == 0, result.stderr

    logdir, _ = made_once(tmp_path_factory, "finished-run", make)
    return logdir / "essay-cartpole" / "done"


@pytest.fixture(scope="session")
def local_sweep(tmp_path_factory):
    """(sweep folder, result): a sweep of 2 lr values x 2 seeds of 2 epochs on the local backend (its worker pool),
    made once for every test of the run: do not change it (copy it with ``shutil.copytree``)."""
    import subprocess

    from tests.helpers import made_once, run_cli

    def make(logdir):
        result = run_cli("experiments.sweep", "--epochs", "2", "--batch-size", "200", "--num-envs", "4", "--seeds",
                         "0-1", "--grid", "lr=0.01,0.02", "--logdir", logdir, "--name", "grid", "--workers", "2")
        return [result.returncode, result.stdout, result.stderr]

    logdir, (code, out, err) = made_once(tmp_path_factory, "local-sweep", make)
    return logdir / "grid", subprocess.CompletedProcess(["experiments.sweep"], code, out, err)
