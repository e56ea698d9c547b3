"""Where a sweep's runs train: one module per backend, each a :class:`Backend`, named in :data:`BACKENDS`.

A backend only consumes the list of jobs (:class:`experiments.sweep_lab.state.Job`: a run to start or to
continue) and reports each run's result to the sweep's :class:`~experiments.sweep_lab.display.Progress`; the
command, the grid, the resume state and the report are the same whatever the backend. To add one: a module
here with a :class:`Backend` subclass, and its line in :data:`BACKENDS`.
"""
from __future__ import annotations

import argparse


class Backend:
    """The interface of a backend; the defaults suit a backend with no flags of its own."""

    name = ""
    """The value of ``--backend``."""
    help = ""
    """Its one-line description in ``--backend``'s help."""
    flags: tuple[str, ...] = ()
    """The ``dest`` of each flag the backend adds: taken with ``--resume`` too, refused with other backends."""

    @staticmethod
    def add_arguments(parser: argparse.ArgumentParser) -> None:
        """Add the backend's own flags."""

    def __init__(self, args: argparse.Namespace):
        """Check the backend's flags and its requirements (UsageError), before anything is written."""
        self.args = args

    def default_workers(self) -> int | None:
        """Runs at once when ``--workers`` is not given (None: the backend decides when it starts)."""
        return None

    def start(self, workers: int | None) -> None:
        """Connect or start what the runs need; a failure here stops the sweep before any run folder."""

    def where(self, workers: int | None) -> str:
        """Where the runs train, for the sweep's first line."""
        raise NotImplementedError

    def run(self, jobs: list, workers: int | None, progress) -> bool:
        """Train every job, reporting each result to ``progress.finished``; False if interrupted."""
        raise NotImplementedError

    def close(self) -> None:
        """Stop what :meth:`start` started."""


def _registry() -> dict[str, type[Backend]]:
    from experiments.sweep_lab.backends.local import LocalBackend
    from experiments.sweep_lab.backends.ray import RayBackend

    return {backend.name: backend for backend in (LocalBackend, RayBackend)}


BACKENDS = _registry()
"""``--backend`` name -> backend class; the first is the default."""
