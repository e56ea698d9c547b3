"""Where, from what and how a run was made: ``run.json`` next to ``config.json``.

``run.json`` holds a list of sessions, one per process that trained the run (the first training, then each
resume), each with the command line, the start and end time (UTC), how it ended (``finished``, ``stopped``,
``failed`` with a one-line reason; ``running`` while it trains, and still so if the process was killed),
the host name, the Ray node id when the run was a Ray trial (``ray_node_id``), the project's git commit and
whether its tree had uncommitted changes, and the versions of Python, TensorFlow, gymnasium and numpy.
Every write replaces the file through a rename, so it is never half-written.
"""
from __future__ import annotations

import datetime
import json
import os
import platform
import shlex
import socket
import subprocess
import sys
from importlib import metadata

from blocs.errors import UsageError, message_line
from agents.files import write_atomic

RUN_FILE = "run.json"
PACKAGES = ("tensorflow", "gymnasium", "numpy")
ENDINGS = ("finished", "stopped", "failed")
UNRECORDED = "ended without recording how (its process was killed, or its machine lost)"


def now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def command_line() -> str:
    """This process's command as it was typed: ``python -m <module> ...`` for a module run with ``-m``."""
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    head = ["python", "-m", spec.name] if spec is not None and spec.name else ["python", sys.argv[0]]
    return shlex.join(head + sys.argv[1:])


def git_state(folder: str | None = None) -> dict:
    """``{"commit": sha or None, "dirty": bool or None}`` of the git checkout holding this project."""
    folder = folder or os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

    def git(*args):
        return subprocess.run(["git", "-C", folder, *args], capture_output=True, text=True, timeout=10)

    try:
        top = git("rev-parse", "--show-toplevel")
        if top.returncode != 0 or os.path.realpath(top.stdout.strip()) != os.path.realpath(folder):
            return {"commit": None, "dirty": None}  # not a checkout of this project (an installed copy)
        head = git("rev-parse", "HEAD")
        if head.returncode != 0:
            return {"commit": None, "dirty": None}
        status = git("status", "--porcelain", "--untracked-files=no")
        return {"commit": head.stdout.strip(),
                "dirty": bool(status.stdout.strip()) if status.returncode == 0 else None}
    except (OSError, subprocess.SubprocessError):  # no git here
        return {"commit": None, "dirty": None}


def versions() -> dict:
    found = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    return found


def ray_node_id() -> str | None:
    """The Ray node this process runs on, when it is a Ray worker or driver (Ray is never imported here)."""
    ray = sys.modules.get("ray")
    try:
        if ray is not None and ray.is_initialized():
            return ray.get_runtime_context().get_node_id()
    except Exception:  # a Ray in a state we cannot ask: leave it out rather than fail the run
        pass
    return None


def read(run_dir: str) -> list[dict]:
    """The sessions of ``run_dir``'s ``run.json`` (empty when there is none, or it is unreadable)."""
    try:
        with open(os.path.join(run_dir, RUN_FILE), encoding="utf-8") as f:
            sessions = json.load(f).get("sessions", [])
        return [s for s in sessions if isinstance(s, dict)] if isinstance(sessions, list) else []
    except (OSError, ValueError, AttributeError):
        return []


def check_readable(run_dir: str, shown: str | None = None) -> None:
    """UsageError when ``run_dir`` has a ``run.json`` that is not the sessions record this module writes:
    the earlier sessions' provenance is refused rather than replaced."""
    path = os.path.join(run_dir, RUN_FILE)
    if not os.path.exists(path):
        return
    shown = os.path.join(shown or run_dir, RUN_FILE)
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except ValueError as exc:
        problem = f"is not valid JSON ({exc})"
    except OSError as exc:
        problem = f"cannot be read ({exc.strerror})"
    else:
        sessions = data.get("sessions") if isinstance(data, dict) else None
        if isinstance(sessions, list) and all(isinstance(s, dict) for s in sessions):
            return
        problem = "'sessions' is not a list of sessions"
    raise UsageError(f"{shown} {problem}; the file is damaged, so the run is not resumed: restore it, or move it "
                     f"aside to resume without the earlier sessions' record")


def _write(run_dir: str, sessions: list[dict]) -> None:
    write_atomic(os.path.join(run_dir, RUN_FILE), json.dumps({"sessions": sessions}, indent=2) + "\n")


class Session:
    """One process's part of a run: appended to ``run.json`` when it starts, completed by :meth:`end`."""

    def __init__(self, run_dir: str, command: str | None = None, **extra):
        self.run_dir = run_dir
        self.record = {"command": command if command is not None else command_line(), "started": now(),
                       "ended": None, "status": "running", "reason": None, "host": socket.gethostname(),
                       "ray_node_id": ray_node_id(), **git_state(), "versions": versions(), **extra}
        earlier = read(run_dir)
        for session in earlier:
            if session.get("status") == "running":  # its process could not say how it ended
                session.update(status="stopped", reason=session.get("reason") or UNRECORDED)
        self._sessions = earlier + [self.record]
        _write(run_dir, self._sessions)

    def end(self, status: str, reason: str | None = None) -> None:
        if status not in ENDINGS:
            raise ValueError(f"unknown ending {status!r}")
        self.record.update(ended=now(), status=status, reason=reason)
        _write(self.run_dir, self._sessions)


def close_open_session(run_dir: str, status: str, reason: str) -> bool:
    """End the last session of ``run_dir`` as ``status`` if it is still ``running`` (its process was stopped
    from outside: a Ray trial ended by the sweep, or lost with its node). True if one was ended."""
    sessions = read(run_dir)
    if not sessions or sessions[-1].get("status") != "running":
        return False
    sessions[-1].update(status=status, reason=reason)
    _write(run_dir, sessions)
    return True


def one_line(exc: BaseException) -> str:
    """An exception as the one line a session's ``reason`` keeps."""
    text = message_line(exc, empty="")
    if isinstance(exc, UsageError):
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def last_session(run_dir: str) -> dict | None:
    sessions = read(run_dir)
    return sessions[-1] if sessions else None


def where(session: dict | None) -> str:
    """``host`` or ``host (Ray node 0123abcd)`` for a table; ``?`` when the run has no ``run.json``."""
    if not session:
        return "?"
    text = str(session.get("host") or "?")
    node = session.get("ray_node_id")
    return f"{text} (Ray node {node[:8]})" if node else text
