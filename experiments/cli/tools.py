"""The tools with a console script: ``reinforce-<tool>`` runs ``python -m <module>``.

The one list of them: setup.py reads this file (without importing the package, so it imports nothing) for
its ``console_scripts``, and :mod:`experiments.cli.console` for the function each script calls.
"""

TOOLS = {
    "train": "experiments.train",
    "play": "experiments.play",
    "sweep": "experiments.sweep",
    "plot": "experiments.plot",
    "variance": "experiments.variance",
    "bisect": "experiments.bisect",
    "benchmark": "experiments.benchmark",
    "reproduce": "experiments.reproduce",
    "screenshots": "experiments.screenshots",
    "doctor": "experiments.doctor",
}
"""Tool name -> the module whose command line its script runs."""


def script(tool: str) -> str:
    """The console script's name: ``reinforce-<tool>``."""
    return f"reinforce-{tool}"
