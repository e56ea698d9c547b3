"""Shared command-line plumbing: one-line usage errors with exit code 2, never a traceback."""
from __future__ import annotations

import argparse
import os
import sys
from typing import Callable

from blocs.errors import UsageError

USAGE_EXIT = 2


class ArgumentParser(argparse.ArgumentParser):
    """argparse with its errors on one line (``<prog>: error: ...``) and exit code 2."""

    def error(self, message: str):
        self.exit(USAGE_EXIT, f"{self.prog}: error: {message} (see --help)\n")


def run_main(main: Callable[[list[str] | None], int], argv: list[str] | None = None, prog: str = "") -> int:
    """Call ``main``; a UsageError becomes one line on stderr and exit code 2."""
    try:
        return main(argv)
    except UsageError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return USAGE_EXIT


def int_list(text: str) -> tuple[int, ...]:
    """``"32,32"`` -> ``(32, 32)`` for argparse."""
    try:
        values = tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers such as 32,32, got {text!r}") from None
    return values


def display_path(path: str) -> str:
    """``path`` relative to the working directory when it lies below it, absolute otherwise."""
    rel = os.path.relpath(path)
    return rel if not rel.startswith("..") else os.path.abspath(path)


def folder_name(text: str) -> str:
    if not text or "/" in text or "\\" in text or text in (".", ".."):
        raise argparse.ArgumentTypeError(f"expected a plain folder name without '/', got {text!r}")
    return text
