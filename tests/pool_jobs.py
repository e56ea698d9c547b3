"""Jobs for the worker-pool tests (tests/units/test_workers.py): module-level, so a spawned worker can import them."""
import os
import signal
import time


def pid() -> int:
    time.sleep(0.05)
    return os.getpid()


def add(a, b):
    return a + b


def fail(message):
    raise ValueError(message)


def leave(code):
    raise SystemExit(code)


def die():
    os.kill(os.getpid(), signal.SIGKILL)


def sleep(seconds, marker):
    open(marker, "w").close()  # the job has started: its worker takes Ctrl-C now
    time.sleep(seconds)


def sleep_until_interrupted(seconds, marker):
    try:
        open(marker, "w").close()
        time.sleep(seconds)
    except KeyboardInterrupt:
        return "interrupted"
    return "slept"


def own_a_pool(folder):
    """Start a pool's two workers on jobs that write their pid into ``folder``, then sleep; wait to be killed."""
    from experiments.runs.workers import WorkerPool

    pool = WorkerPool(2)
    for i in range(2):
        pool.submit(write_pid_then_sleep, os.path.join(folder, f"worker-{i}"))
    time.sleep(600)


def write_pid_then_sleep(path):
    with open(path + ".tmp", "w") as f:
        f.write(str(os.getpid()))
    os.rename(path + ".tmp", path)
    time.sleep(600)  # busy when the owner dies: only the kernel's parent-death signal can end it


def interrupt_itself():
    raise KeyboardInterrupt("on purpose")


def write_pid_then_loop(path, busy):
    """Write this worker's pid, then never return: sleeping, or (``busy``) holding the processor."""
    with open(path + ".tmp", "w") as f:
        f.write(str(os.getpid()))
    os.rename(path + ".tmp", path)
    while True:
        if not busy:
            time.sleep(1)
