"""The local backend: the runs on this machine's :class:`experiments.runs.workers.WorkerPool`, at most
``--workers`` at once, each worker paying TensorFlow's import once for all the runs it trains."""
from __future__ import annotations

import concurrent.futures
import os
import signal
import sys

from experiments.runs import provenance
from experiments.runs.workers import JobInterrupted, WorkerDied, WorkerPool
from experiments.sweep_lab.backends import Backend
from experiments.sweep_lab.job import execute, unreported


class LocalBackend(Backend):
    name = "local"
    help = "a pool of worker processes on this machine (default)"

    def default_workers(self) -> int:
        return os.cpu_count() or 1

    def where(self, workers: int | None) -> str:
        return f"{workers} worker process(es)"

    def run(self, jobs: list, workers: int | None, progress) -> bool:
        pool = WorkerPool(workers or self.default_workers())
        try:
            return _run_on(pool, jobs, pool.size, progress)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _run_on(pool, jobs: list, workers: int, progress) -> bool:
    """At most ``workers`` jobs submitted at once (so "running" means running). The first Ctrl-C stops
    submitting and stops the running runs, which keep their completed epochs; a second ends them at once.
    Returns False if interrupted."""
    pending = list(reversed(jobs))
    running: dict[concurrent.futures.Future, object] = {}
    interrupts = 0
    while pending or running:
        try:
            while pending and len(running) < workers and not interrupts:
                job = pending.pop()
                running[pool.submit(execute, job.spec, None, job.resume)] = job.spec
                progress.started(job.spec.key)
            done, _ = concurrent.futures.wait(list(running), timeout=1.0,
                                              return_when=concurrent.futures.FIRST_COMPLETED)
            for future in done:
                spec = running.pop(future)
                try:
                    result = future.result()
                except JobInterrupted:
                    result = unreported(spec.key, "interrupted", "interrupted before the first epoch")
                except WorkerDied as exc:  # killed, out of memory...: the pool has replaced the worker
                    result = unreported(spec.key, "failed", str(exc))
                    if os.path.isdir(spec.run_dir):  # its run.json still says running: it is not
                        provenance.close_open_session(spec.run_dir, "failed", str(exc))
                except Exception as exc:  # noqa: BLE001 - execute reports its own errors; this is the pool's
                    result = unreported(spec.key, "failed", f"{type(exc).__name__}: {exc}")
                progress.finished(result)
            if not interrupts:
                progress.refresh()
        except KeyboardInterrupt as exc:
            interrupts += 1
            pending.clear()
            signum = getattr(exc, "signum", signal.SIGINT)  # SIGTERM raises a Stopped, Ctrl-C a SignalInterrupt
            progress.stopped_by = signum
            if interrupts == 1:
                pool.interrupt()  # also when only this process got the Ctrl-C
            else:
                pool.terminate()
            again = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
            by = "" if signum == signal.SIGINT else f" by {signal.Signals(signum).name}"
            print(f"\ninterrupted{by}: no new runs; {len(running)} running run(s) keep their completed epochs"
                  + (" (stopping them now)" if interrupts > 1 else f"; {again} again to stop them at once"),
                  file=sys.stderr, flush=True)
    return not interrupts
