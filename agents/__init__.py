"""The agent (runs one REINFORCE graph in a Session) and the trainer (the epoch loop around it).

``from agents import Trainer`` imports them (and TensorFlow) when they are first asked for, so that a module
of this package that needs neither, such as :mod:`agents.reference_names`, imports without them.
"""
import importlib

__all__ = ["ReinforceAgent", "Trainer"]

_HOMES = {"ReinforceAgent": "agents.reinforce", "Trainer": "agents.trainer"}


def __getattr__(name: str):
    if name in _HOMES:
        return getattr(importlib.import_module(_HOMES[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
