"""Commands the project prints for the user to run, spelled so that they can be pasted as printed.

They name this interpreter (``.venv/bin/python`` when it lives below the working directory, its absolute
path otherwise), so they work whether or not the virtual environment is activated.
"""
from __future__ import annotations

import os
import shlex
import sys


def interpreter() -> str:
    """This Python, relative to the working directory when it lies below it, quoted for a shell."""
    rel = os.path.relpath(sys.executable)
    return shlex.quote(rel if not rel.startswith("..") else os.path.abspath(sys.executable))


def python_module(module: str, *args: str) -> str:
    """``<this python> -m module args...``; the arguments are quoted where a shell needs it."""
    return " ".join([interpreter(), "-m", module, *(shlex.quote(a) for a in args)])


def pip_install(*args: str) -> str:
    """The pip command that installs into this environment: ``pip_install("-e", ".[ray]")``."""
    return python_module("pip", "install", *args)


def path_argument(path: str) -> str:
    """A path as a command's argument, before quoting: relative to the working directory when it lies below
    it, ``./`` before a leading ``-`` (so no command takes it for a flag), ``.`` for the empty path."""
    if not path:
        return "."
    rel = os.path.relpath(path)
    shown = rel if not rel.startswith("..") else os.path.abspath(path)
    return os.path.join(".", shown) if shown.startswith("-") else shown


def shell_path(path: str) -> str:
    """:func:`path_argument`, quoted for a shell."""
    return shlex.quote(path_argument(path))
