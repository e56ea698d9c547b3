"""The worker pool every tool that trains many runs uses (experiments.runs.workers): jobs run in spawned workers
that stay up from one job to the next, a worker that dies fails its job only and is replaced, Ctrl-C reaches
the jobs that run, and no worker outlives the process that owns the pool."""
import os
import subprocess
import sys
import time

import pytest

from experiments.runs.workers import JobInterrupted, JobTimedOut, WorkerDied, WorkerPool
from tests import pool_jobs
from tests.helpers import ROOT

pytestmark = pytest.mark.slow  # each test starts worker processes that import TensorFlow


@pytest.fixture(scope="module")
def pool():
    with WorkerPool(2) as executor:
        yield executor


def test_jobs_run_in_workers_that_stay_up_between_jobs(pool):
    first = [pool.submit(pool_jobs.pid).result(timeout=120) for _ in range(4)]
    assert os.getpid() not in first and 1 <= len(set(first)) <= 2
    futures = [pool.submit(pool_jobs.add, i, 10) for i in range(6)]
    assert [f.result(timeout=60) for f in futures] == [10, 11, 12, 13, 14, 15]


def test_a_job_that_raises_fails_its_future_and_the_worker_goes_on(pool):
    with pytest.raises(ValueError, match="no good"):
        pool.submit(pool_jobs.fail, "no good").result(timeout=60)
    with pytest.raises(SystemExit):  # a user's sys.exit is the job's failure, not the worker's end
        pool.submit(pool_jobs.leave, 0).result(timeout=60)
    assert pool.submit(pool_jobs.add, 1, 2).result(timeout=60) == 3


def test_a_job_that_raises_keyboard_interrupt_itself_fails_as_an_error_not_a_stop(pool):
    """Only a SIGINT stops a job (JobInterrupted); the job's own ``raise KeyboardInterrupt`` is its failure."""
    with pytest.raises(RuntimeError, match="the job raised KeyboardInterrupt itself: on purpose"):
        pool.submit(pool_jobs.interrupt_itself).result(timeout=60)
    assert pool.submit(pool_jobs.add, 2, 2).result(timeout=60) == 4


def test_a_worker_that_dies_fails_its_job_only_and_is_replaced(pool):
    before = pool.submit(pool_jobs.pid).result(timeout=60)
    dying = pool.submit(pool_jobs.die)
    others = [pool.submit(pool_jobs.add, i, 1) for i in range(4)]
    with pytest.raises(WorkerDied, match="ended with exit code -9"):
        dying.result(timeout=60)
    assert [f.result(timeout=120) for f in others] == [1, 2, 3, 4]
    assert pool.submit(pool_jobs.pid).result(timeout=120) > 0 and before > 0


def test_interrupt_stops_the_running_jobs_as_ctrl_c_does(tmp_path):
    with WorkerPool(1) as pool:
        running = pool.submit(pool_jobs.sleep_until_interrupted, 60, str(tmp_path / "one"))
        queued = pool.submit(pool_jobs.add, 1, 1)
        _wait_for(tmp_path / "one")
        pool.interrupt()
        assert running.result(timeout=60) == "interrupted"  # the job's own KeyboardInterrupt handler ran
        assert queued.cancelled()
        plain = pool.submit(pool_jobs.sleep, 60, str(tmp_path / "two"))  # a job that does not handle it
        _wait_for(tmp_path / "two")
        pool.interrupt()
        with pytest.raises(JobInterrupted):
            plain.result(timeout=60)


def test_a_job_past_its_time_limit_has_its_worker_killed_and_replaced(tmp_path):
    """The limit counts from the job's start in its worker, not from the queue nor the worker's own start (a
    first job waits for TensorFlow's import); past it the worker is killed, whether the job sleeps or holds the
    processor, and the next job runs on a new one."""
    with WorkerPool(1) as pool:
        assert pool.submit_within(1.0, pool_jobs.add, 1, 2).result(timeout=120) == 3  # the worker's first job
        stuck = {busy: pool.submit_within(2.0, pool_jobs.write_pid_then_loop, str(tmp_path / f"busy-{busy}"), busy)
                 for busy in (False, True)}
        behind = pool.submit_within(1.0, pool_jobs.pid)  # queued for 4 s and more, but quick once it runs
        pids = []
        for busy, future in stuck.items():
            with pytest.raises(JobTimedOut, match="did not finish within 2 s; its process was ended"):
                future.result(timeout=120)
            pids.append(int((tmp_path / f"busy-{busy}").read_text()))
            assert not _alive(pids[-1])
        assert behind.result(timeout=120) not in pids
        with pytest.raises(ValueError, match="must be > 0"):
            pool.submit_within(0, pool_jobs.add, 1, 1)


def _wait_for(path, limit=120.0):
    deadline = time.monotonic() + limit
    while not path.exists():
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.05)


def test_busy_workers_end_when_the_owner_is_killed(tmp_path):
    """SIGKILL of the process that owns the pool while its workers run jobs: they do not go on as orphans."""
    code = f"from tests import pool_jobs; pool_jobs.own_a_pool({str(tmp_path)!r})"
    owner = subprocess.Popen([sys.executable, "-c", code],
                             cwd=ROOT)
    files = [tmp_path / "worker-0", tmp_path / "worker-1"]
    deadline = time.monotonic() + 120
    while not all(f.exists() for f in files):
        assert time.monotonic() < deadline and owner.poll() is None
        time.sleep(0.1)
    workers = [int(f.read_text()) for f in files]
    owner.kill()
    owner.wait()
    deadline = time.monotonic() + 30
    while any(_alive(pid) for pid in workers):
        assert time.monotonic() < deadline, f"workers {workers} outlived their owner"
        time.sleep(0.1)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_a_warmed_pool_starts_its_workers_before_any_job_and_preloads_their_modules():
    """``warm()`` starts every worker at once (each one's start then overlaps its owner's own work); each imports
    the ``preload`` modules before its first job; a worker that never got a job is not waited for at shutdown."""
    pool = WorkerPool(2, preload=("tests.envs",)).warm()
    try:
        deadline = time.monotonic() + 30
        while len(pool._workers) < 2:
            assert time.monotonic() < deadline, "the warmed pool did not start its workers"
            time.sleep(0.05)
        pids = [worker.process.pid for worker in pool._workers]
        assert pool.busy == 0 and all(_alive(pid) for pid in pids)  # started with no job
        loaded = pool.submit(eval, "'tests.envs' in __import__('sys').modules").result(timeout=120)
        assert loaded is True
    finally:
        pool.shutdown(wait=True)
    assert not any(_alive(pid) for pid in pids)
    idle = WorkerPool(2).warm(1)  # one of the two now, the other when a job needs it
    deadline = time.monotonic() + 30
    while len(idle._workers) < 1:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(0.5)
    assert len(idle._workers) == 1
    pids = [worker.process.pid for worker in idle._workers]
    start = time.monotonic()
    idle.shutdown(wait=True)  # still importing TensorFlow: ended, not waited for
    assert time.monotonic() - start < 2.0
    assert not any(_alive(pid) for pid in pids)
