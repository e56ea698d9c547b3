"""The console scripts: ``reinforce-train``, ``reinforce-sweep``, ... on the environment's PATH.

``reinforce-<tool> ARGS`` is ``python -m experiments.<tool> ARGS`` with this environment's Python, so it
works from any folder once the environment is activated (``source .venv/bin/activate``), or as
``.venv/bin/reinforce-<tool>`` without activating it.
"""
from __future__ import annotations

import importlib

TOOLS = ("train", "play", "sweep", "plot", "variance", "bisect", "benchmark", "reproduce")
"""The tools with a console script, each ``reinforce-<tool>`` -> :func:`<tool>` here."""


def _run(tool: str) -> int:
    from experiments.cli import run_main

    module = importlib.import_module(f"experiments.{tool}")
    module.PROG = f"reinforce-{tool}"  # usage lines and errors name the command that was typed
    if hasattr(module, "entry"):
        return module.entry()
    return run_main(module.main, prog=module.PROG)


def train() -> int:
    return _run("train")


def play() -> int:
    return _run("play")


def sweep() -> int:
    return _run("sweep")


def plot() -> int:
    return _run("plot")


def variance() -> int:
    return _run("variance")


def bisect() -> int:
    return _run("bisect")


def benchmark() -> int:
    return _run("benchmark")


def reproduce() -> int:
    return _run("reproduce")
