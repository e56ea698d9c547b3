"""Commands printed for the user to paste: every path quoted for the shell, never read as a flag."""
from __future__ import annotations

import os
import shlex

from experiments.cli import display_path


def shell_path(path: str) -> str:
    """``path`` as a shell word: shown relative to the working directory where it lies below it, ``./``
    before a leading ``-`` (so no command takes it for a flag), ``.`` for the empty path, quoted."""
    shown = display_path(path) if path else "."
    if shown.startswith("-"):
        shown = os.path.join(".", shown)
    return shlex.quote(shown)
