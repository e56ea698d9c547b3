"""The console scripts: ``reinforce-train``, ``reinforce-sweep``, ... on the environment's PATH.

``reinforce-<tool> ARGS`` is ``python -m experiments.<tool> ARGS`` with this environment's Python, so it
works from any folder once the environment is activated (``source .venv/bin/activate``), or as
``.venv/bin/reinforce-<tool>`` without activating it. Each script calls the function named after its tool
here, made for every tool of :data:`experiments.cli.tools.TOOLS`.

The folder the command is typed in comes first on ``sys.path``, as ``python -m`` puts it there: a user's
module named on the command line (an env, a baseline, a part, an exercise's solution) imports from it in both
forms, and so do the sweep's and the bisect's worker processes, which start with the command's ``sys.path``.
"""
from __future__ import annotations

import importlib
import os
import sys

from experiments.cli import tools

TOOLS = tuple(tools.TOOLS)
"""The tools with a console script, each ``reinforce-<tool>`` -> ``<tool>()`` here."""


def see_the_working_directory() -> None:
    """Put the current folder first on ``sys.path`` (a console script starts with its own folder there, the
    environment's ``bin/``, where no user's module is)."""
    sys.path.insert(0, os.getcwd())


def _run(tool: str) -> int:
    see_the_working_directory()
    module = importlib.import_module(tools.TOOLS[tool])
    module.PROG = tools.script(tool)  # usage lines and errors name the command that was typed
    return module.entry()


def _entry(tool: str):
    def entry() -> int:
        return _run(tool)

    entry.__name__ = entry.__qualname__ = tool
    entry.__doc__ = f"``{tools.script(tool)}``: the command line of ``python -m {tools.TOOLS[tool]}``."
    return entry


for _tool in TOOLS:
    globals()[_tool] = _entry(_tool)
del _tool
