"""The learning checks the bisect and the exercises run: ``--check quick`` (the default) or ``--check essay``.

A learning check is the integration test's budget and pass criterion: the reference's settings (a preset
with some fields changed), the goal and window of the moving average, and the seeds. ``essay`` is the essay's
own: 50 epochs of 5000 env steps, a 5-epoch average of 195 on CartPole-v0. ``quick`` reaches the same verdicts
on every built-in bug and every wrong part of the tests in a fraction of the env steps; docs/debugging.md
("How the learning check was chosen") has the measurement that chose it
(``python -m experiments.bisect_lab.calibrate``).

This module imports nothing heavy: the command's ``--help`` reads it.
"""
from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class LearningCheck:
    """A budget and a criterion for the reference and the parts put into it."""

    preset: str
    """The preset the reference's settings start from."""
    changes: dict
    """Config fields changed from the preset's."""
    goal: float
    """The moving average of the batch mean return must reach this..."""
    window: int
    """...over this many epochs..."""
    seeds: tuple
    """...on every one of these seeds (the default of --seeds)."""
    summary: str
    """One line for --help."""


CHECKS: dict[str, LearningCheck] = {
    "quick": LearningCheck(
        preset="essay-cartpole", changes={"epochs": 80, "batch_size": 1000, "num_envs": 5, "lr": 0.02},
        goal=195.0, window=5, seeds=(0, 1, 2),
        summary="the default: a 5-epoch average of 195 within 80 epochs of 1000 env steps, 5 sub-envs, Adam at 0.02"),
    "essay": LearningCheck(
        preset="essay-cartpole", changes={}, goal=195.0, window=5, seeds=(0, 1, 2),
        summary="the essay's own: a 5-epoch average of 195 within 50 epochs of 5000 env steps"),
}
DEFAULT_CHECK = "quick"
