"""The run lock: one writer per run folder, for the whole life of the process that writes it."""
from __future__ import annotations

import fcntl
import os

from blocs.errors import UsageError


class RunLock:
    """An exclusive lock on a run folder for the whole life of its writer, so two processes never write the
    same run (a fresh training, a resume, a sweep's run).

    The lock is an ``flock`` on the folder itself: nothing is written, and it goes away with the process.
    Within one process it is re-entrant (a second ``RunLock`` of the same folder counts up). The command that
    opens a run (creates its folder or resumes it) takes it; what trains into the folder checks that it is
    held. A refusal names the other process where the system tells it
    (``/proc/locks``).
    """

    _held: dict = {}
    """realpath -> [file descriptor, count] of the folders this process holds."""

    def __init__(self, run_dir: str, what: str = "run folder"):
        self._key = os.path.realpath(run_dir)
        held = RunLock._held.get(self._key)
        if held is not None:
            held[1] += 1
            return
        try:
            fd = os.open(run_dir, os.O_RDONLY)
        except OSError as exc:
            raise UsageError(f"cannot open {what} {run_dir!r}: {exc.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = lock_holder(fd)
            os.close(fd)
            raise UsageError(f"{what} {run_dir!r} is being written by another process{holder}; wait for it "
                             f"to end") from None
        RunLock._held[self._key] = [fd, 1]

    @staticmethod
    def holds(run_dir: str) -> bool:
        """Whether this process holds ``run_dir``'s lock."""
        return os.path.realpath(run_dir) in RunLock._held

    def release(self) -> None:
        held = RunLock._held.get(self._key) if self._key is not None else None
        self._key = None
        if held is None:
            return
        held[1] -= 1
        if held[1] == 0:
            os.close(held[0])
            for key, value in list(RunLock._held.items()):
                if value is held:
                    del RunLock._held[key]

    def __enter__(self) -> "RunLock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def lock_holder(fd: int) -> str:
    """`` (pid N: command)`` of the process holding an ``flock`` on the open folder ``fd``, from
    ``/proc/locks``; empty where the system does not say."""
    try:
        info = os.fstat(fd)
        device = f"{os.major(info.st_dev):02x}:{os.minor(info.st_dev):02x}:{info.st_ino}"
        with open("/proc/locks", encoding="ascii", errors="replace") as f:
            for line in f:
                parts = line.split()
                if len(parts) >= 6 and parts[1] == "FLOCK" and parts[5] == device:
                    pid = parts[4]
                    try:
                        with open(f"/proc/{pid}/cmdline", "rb") as g:
                            command = g.read().replace(b"\0", b" ").decode(errors="replace").strip()
                    except OSError:
                        command = ""
                    command = command if len(command) <= 80 else command[:77] + "..."
                    return f" (pid {pid}{': ' + command if command else ''})"
    except (OSError, ValueError):
        pass
    return ""
