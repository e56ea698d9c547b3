"""The one way the tools run many trainings: a pool of spawned worker processes, each of which imports
TensorFlow once and then trains one run after another, each in its own ``tf.Graph`` and session.

A sweep's local backend, the bisect, the exercises' learning check and ``reproduce`` submit their runs here.
:class:`WorkerPool` is a :class:`concurrent.futures.Executor`: ``submit(function, *args)`` gives a future
of the function's result in a worker (the function and its arguments must pickle: module-level functions,
plain data). A worker that dies in a job (killed, out of memory, a crash in native code) fails that job's
future with :class:`WorkerDied` and is replaced; the other jobs go on. A job given a time limit
(:meth:`WorkerPool.submit_within`) that is still running past it has its worker killed and replaced, and its
future fails with :class:`JobTimedOut`: code that never returns cannot hold the pool.

Numbers: TensorFlow sizes its CPU thread pool from the first session a process makes, so each worker makes
that session as a command does (:func:`first_session_as_a_command`) before its first job. A run in a worker
therefore has the numbers of the same run made by ``python -m experiments.train``, bit for bit. (A pool made
with ``tensorflow=False``, for jobs that need none, such as a numpy part's contract checks, makes no session.)

Signals: a worker ignores Ctrl-C between jobs; during one, its first SIGINT raises KeyboardInterrupt (a
:class:`blocs.errors.SignalInterrupt`) in the job (training stops and keeps its completed epochs) and later
ones are ignored; a plain KeyboardInterrupt that escapes a job is the job's own raise, so its error. The
pool's owner decides: :meth:`WorkerPool.interrupt` passes a SIGINT to every busy worker,
:meth:`WorkerPool.terminate` ends them at once (``kill=True``: by SIGKILL, which no job's code can ignore). A
worker also ends when the process that owns the pool is gone (its pipe closes, and on Linux the kernel sends it
SIGTERM), so no run trains on as an orphan. A worker told to stop ends at once (``os._exit``): a thread a job
left running, a user's non-daemon one included, does not keep it alive.
"""
from __future__ import annotations

import concurrent.futures
import importlib
import multiprocessing
import os
import queue
import signal
import sys
import threading
import time
from multiprocessing.connection import wait

from blocs.errors import SignalInterrupt, marks_interrupts, message_line


class WorkerDied(Exception):
    """The worker process running a job ended without giving its result."""

    def __init__(self, exitcode):
        super().__init__(f"the run's process ended with exit code {exitcode}")
        self.exitcode = exitcode


class JobInterrupted(Exception):
    """A job stopped by KeyboardInterrupt that it did not handle itself."""


class JobTimedOut(Exception):
    """A job still running ``seconds`` after it started: its worker was killed."""

    def __init__(self, seconds: float):
        super().__init__(f"the job did not finish within {seconds:g} s; its process was ended")
        self.seconds = seconds


def first_session_as_a_command() -> None:
    """Make this process's first TensorFlow session as a command makes its agent's (``tf_threads=1``):
    TensorFlow sizes its CPU thread pool from it, and a run's last bits depend on that pool."""
    from blocs.callables import session_config
    from blocs.tf1 import tf, tf1

    graph = tf.Graph()
    with graph.as_default():
        one = tf1.constant(1.0)
    with tf1.Session(graph=graph, config=session_config(1)) as session:
        session.run(one)


def _end_with_parent() -> None:
    """Ask Linux for SIGTERM when the parent process dies (elsewhere the closed pipe ends the worker)."""
    try:
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


@marks_interrupts
def _interrupt_once(signum, frame):
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise SignalInterrupt


def _worker_main(connection, parent_pid: int, preload: tuple = (), tensorflow: bool = True) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _end_with_parent()
    if os.getppid() != parent_pid:  # the parent died before the request above was made
        return
    if tensorflow:
        first_session_as_a_command()
    for name in preload:  # the modules the jobs will import, while the pool's owner is still busy elsewhere
        importlib.import_module(name)
    while True:
        try:
            message = connection.recv()
        except (EOFError, OSError):
            message = None  # the pool's owner is gone
        if message is None:
            _exit_now()
        try:
            connection.send(("started", None))  # a time limit counts from here, not from the worker's start
            reply = _run_job(*message)
            connection.send(reply)
        except (BrokenPipeError, OSError):
            _exit_now()
        except Exception as exc:  # noqa: BLE001 - a result or an exception that does not pickle
            connection.send(("error", RuntimeError(f"{type(exc).__name__}: {exc}")))


def _exit_now() -> None:
    """End the worker at once: a thread its jobs left running (a user's non-daemon one) cannot keep it alive."""
    try:
        sys.stdout.flush(), sys.stderr.flush()
    finally:
        os._exit(0)


def _run_job(function, args) -> tuple:
    """The reply for ``function(*args)``, run with Ctrl-C taken as :func:`_interrupt_once` says."""
    signal.signal(signal.SIGINT, _interrupt_once)
    try:
        return "ok", function(*args)
    except SignalInterrupt:
        return "interrupted", None
    except KeyboardInterrupt as exc:  # raised by the job's code itself: no signal raises a plain one here
        return "error", RuntimeError(f"the job raised KeyboardInterrupt itself: {message_line(exc, '(no message)')}")
    except BaseException as exc:  # noqa: B902 - a user's SystemExit included: the job failed, the worker goes on
        return "error", exc
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


class _Worker:
    """One worker process and the pipe to it; ``job`` is the (future, function, args, time limit) it runs, if
    any, and ``deadline`` the monotonic time past which it is killed (once the job has started, with a limit)."""

    def __init__(self, context, preload: tuple = (), tensorflow: bool = True):
        self.connection, child = context.Pipe(duplex=True)
        self.process = context.Process(target=_worker_main, args=(child, os.getpid(), preload, tensorflow),
                                       daemon=True, name="reinforce-blocs worker")
        self.process.start()
        child.close()
        self.job = None
        self.deadline = None
        self.used = False
        """Whether a job was ever sent to it (an unused worker may still be starting: it is not waited for)."""

    def send(self, job) -> None:
        self.job, self.deadline, self.used = job, None, True
        self.connection.send((job[1], job[2]))

    def start_clock(self) -> None:
        """The job has started: its time limit, if it has one, counts from now."""
        seconds = self.job[3]
        self.deadline = None if seconds is None else time.monotonic() + seconds

    def end_if_overdue(self, now: float) -> bool:
        """Kill the process if its job is past its deadline (not terminate: the code may be one that handles or
        blocks SIGTERM); whether it did."""
        if self.job is None or self.deadline is None or self.deadline > now:
            return False
        self.process.kill()
        self.process.join()
        return True

    def reply(self) -> tuple:
        """What came from the job: ``("started", None)`` as it starts, then what it ended with: ``("ok",
        result)``, ``("interrupted", None)``, ``("error", exception)``, or ``("died", WorkerDied)`` when the
        process ended without a reply."""
        try:
            return self.connection.recv()
        except (EOFError, OSError):
            self.process.join()
            return "died", WorkerDied(self.process.exitcode)
        except Exception as exc:  # noqa: BLE001 - a result that does not unpickle here
            return "error", RuntimeError(f"the job's result could not be read ({type(exc).__name__}: {exc})")


class WorkerPool(concurrent.futures.Executor):
    """``workers`` spawned processes (TensorFlow does not survive a fork) that run submitted jobs one after
    another. Started lazily, a worker when there is a job for it, unless :meth:`warm` starts them all at once.
    Each worker imports the modules of ``preload`` after its first session, before its first job
    (``tensorflow=False``: no session, and no TensorFlow unless a module or a job imports it)."""

    def __init__(self, workers: int, preload: tuple = (), tensorflow: bool = True):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.size = workers
        self._start = (tuple(preload), tensorflow)  # what each worker is started with (_Worker)
        self._warm = 0  # workers that warm() asked for and the pool's thread has not started yet
        self._context = multiprocessing.get_context("spawn")
        self._workers: list[_Worker] = []
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._wake_reader, self._wake_writer = self._context.Pipe(duplex=False)
        self._lock = threading.Lock()
        self._closing = False
        self._thread = threading.Thread(target=self._serve, name="worker pool", daemon=True)
        self._thread.start()

    # --- the Executor interface -----------------------------------------------------------------------------
    def submit(self, function, /, *args, **kwargs) -> concurrent.futures.Future:
        if kwargs:
            raise TypeError("WorkerPool.submit takes positional arguments only")
        return self.submit_within(None, function, *args)

    def submit_within(self, seconds: float | None, function, /, *args) -> concurrent.futures.Future:
        """:meth:`submit`, with a time limit: a job still running ``seconds`` after it started (in its worker,
        not in the queue) fails with :class:`JobTimedOut`, its worker killed and replaced. None: no limit."""
        if seconds is not None and not seconds > 0:
            raise ValueError(f"a time limit must be > 0 seconds, got {seconds}")
        future = concurrent.futures.Future()
        with self._lock:
            if self._closing:
                raise RuntimeError("cannot submit to a pool that is shut down")
            self._queue.put((future, function, args, seconds))
            _wake(self._wake_writer)
        return future

    def warm(self, count: int | None = None) -> "WorkerPool":
        """Start ``count`` workers (None: all of them) now, without waiting for a job: their start (an
        interpreter, TensorFlow's import and first session if they make one, ``preload``) then overlaps what the
        pool's owner does before it submits; the others start when there is a job for them. A worker that never
        gets a job is ended at shutdown without being waited for."""
        with self._lock:
            self._warm = self.size if count is None else max(0, min(count, self.size))
            _wake(self._wake_writer)
        return self

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._lock:
            self._closing = True
            if cancel_futures:
                _cancel_all(self._queue)
            _wake(self._wake_writer)
        if wait:
            self._thread.join()

    # --- what a pool's owner does on Ctrl-C ------------------------------------------------------------------
    @property
    def busy(self) -> int:
        return sum(worker.job is not None for worker in list(self._workers))

    def interrupt(self) -> None:
        """Cancel the queued jobs and pass a SIGINT to every busy worker: each job stops as Ctrl-C stops it."""
        with self._lock:
            _cancel_all(self._queue)
        for worker in [w for w in list(self._workers) if w.job is not None and w.process.is_alive()]:
            os.kill(worker.process.pid, signal.SIGINT)

    def terminate(self, kill: bool = False) -> None:
        """End every worker now, not waiting for its job (its future fails with WorkerDied); ``kill``: by SIGKILL."""
        with self._lock:
            self._closing = True
            _cancel_all(self._queue)
        for worker in [w for w in list(self._workers) if w.process.is_alive()]:
            (worker.process.kill if kill else worker.process.terminate)()
        _wake(self._wake_writer)

    # --- the pool's own thread ---------------------------------------------------------------------------------
    def _serve(self) -> None:
        try:
            while True:
                self._dispatch()
                with self._lock:
                    if self._closing and self._queue.empty() and not self.busy:
                        break
                busy = [w for w in self._workers if w.job]
                ready = wait([self._wake_reader] + [w.connection for w in busy] + [w.process.sentinel for w in busy],
                             timeout=_first_deadline(busy))
                if self._wake_reader in ready:
                    os.read(self._wake_reader.fileno(), 4096)
                for worker in busy:
                    if worker.connection in ready or worker.process.sentinel in ready:
                        self._collect(worker)
                self._end_overdue()
        finally:
            _stop(self._workers)
            self._workers.clear()
            _cancel_all(self._queue)

    def _dispatch(self) -> None:
        """Hand queued jobs to idle workers, starting workers up to the pool's size (first those :meth:`warm`
        asked for)."""
        if self._warm:
            wanted, self._warm = self._warm, 0
            while len(self._workers) < wanted and not self._closing:
                self._start_worker()
        while True:
            idle = [w for w in self._workers if w.job is None]
            if not idle and len(self._workers) >= self.size:
                return
            try:
                job = self._queue.get_nowait()
            except queue.Empty:
                return
            if not job[0].set_running_or_notify_cancel():
                continue
            worker = idle[0] if idle else self._start_worker()
            try:
                worker.send(job)
            except (BrokenPipeError, OSError):
                _drop(self._workers, worker)
                job[0].set_exception(WorkerDied(worker.process.exitcode))

    def _start_worker(self) -> _Worker:
        worker = _Worker(self._context, *self._start)
        self._workers.append(worker)
        return worker

    def _end_overdue(self) -> None:
        """Kill the workers whose jobs are past their deadline: each future fails with JobTimedOut."""
        now = time.monotonic()
        for worker in [w for w in self._workers if w.end_if_overdue(now)]:
            future, seconds = worker.job[0], worker.job[3]
            _drop(self._workers, worker)
            future.set_exception(JobTimedOut(seconds))

    def _collect(self, worker: _Worker) -> None:
        """The result of ``worker``'s job, or its death: the future is settled, the worker freed or replaced."""
        future = worker.job[0]
        kind, value = worker.reply()
        if kind == "started":
            worker.start_clock()
            return
        if kind == "died":
            _drop(self._workers, worker)
        worker.job = None
        _settle(future, kind, value)


def _drop(workers: list, worker: _Worker) -> None:
    """Take ``worker`` (dead, or killed past its deadline) out of ``workers``: a new one starts when a job needs
    it."""
    worker.job = None
    worker.connection.close()
    workers.remove(worker)


def _wake(writer) -> None:
    """Wake the pool's thread from its wait (a byte on its pipe)."""
    try:
        os.write(writer.fileno(), b"!")
    except OSError:
        pass


def _settle(future: concurrent.futures.Future, kind: str, value) -> None:
    """Settle ``future`` with what its job ended with (a :meth:`_Worker.reply` other than ``started``)."""
    if kind == "ok":
        future.set_result(value)
    else:
        future.set_exception(JobInterrupted("the job was stopped by Ctrl-C") if kind == "interrupted" else value)


def _cancel_all(jobs: queue.SimpleQueue) -> None:
    """Cancel every job still queued."""
    while True:
        try:
            future = jobs.get_nowait()[0]
        except queue.Empty:
            return
        future.cancel()


def _first_deadline(busy: list[_Worker]) -> float | None:
    """Seconds until the first deadline of the busy workers' jobs (None: no job has one)."""
    deadlines = [w.deadline for w in busy if w.deadline is not None]
    return max(0.0, min(deadlines) - time.monotonic()) if deadlines else None


def _stop(workers: list[_Worker]) -> None:
    """Ask each worker to end, and wait for it (at most 10 s before it is terminated); one that never had a job
    may still be importing TensorFlow, and is terminated at once."""
    for worker in workers:
        if not worker.used and worker.process.is_alive():
            worker.process.terminate()
            continue
        try:
            worker.connection.send(None)
        except (BrokenPipeError, OSError):
            pass
    for worker in workers:
        worker.process.join(timeout=10)
        if worker.process.is_alive():
            worker.process.terminate()
            worker.process.join(timeout=5)
        if worker.process.is_alive():  # its code ignores SIGTERM
            worker.process.kill()
            worker.process.join()
        worker.connection.close()
