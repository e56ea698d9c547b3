"""The learning checks the bisect and the exercises run: ``--check quick`` (the default) or ``--check essay``.

A learning check is the integration test's budget and pass criterion: the reference's settings (a preset
with some fields changed), the goal and window of the moving average, and the seeds. ``essay`` is the essay's
own: 50 epochs of 5000 env steps, a 5-epoch average of 195 on CartPole-v0. ``quick`` reaches the same verdicts
on every built-in bug and every wrong part of the tests in a fraction of the env steps, and ends a run that
falls below one of its floors (milestones the reference clears on every seed measured) instead of running
it to the end of its budget; docs/debugging.md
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
    floors: tuple = ()
    """The criterion's floors, ``(epochs, average)``: a run whose best moving average after that many epochs is
    below it stops there, failed (:class:`blocs.criterion.Criterion`). Measured with these settings; a flag
    that changes the training or the window drops them (:data:`FLOOR_FIELDS`)."""


CHECKS: dict[str, LearningCheck] = {
    "quick": LearningCheck(
        preset="essay-cartpole", changes={"epochs": 80, "batch_size": 1000, "num_envs": 5, "lr": 0.02},
        goal=195.0, window=5, seeds=(0, 1, 2), floors=((10, 35.0), (30, 100.0)),
        summary="the default: a 5-epoch average of 195 within 80 epochs of 1000 env steps, 5 sub-envs, Adam at "
                "0.02; a run below 35 after 10 epochs or 100 after 30 stops there, failed"),
    "essay": LearningCheck(
        preset="essay-cartpole", changes={}, goal=195.0, window=5, seeds=(0, 1, 2),
        summary="the essay's own: a 5-epoch average of 195 within 50 epochs of 5000 env steps"),
}
DEFAULT_CHECK = "quick"
FLOOR_FIELDS = ("env_id", "batch_size", "num_envs", "hidden_sizes", "lr", "gamma")
"""The settings a check's floors were measured with: a flag that changes one of them (or the window) drops the
floors, since the reference's runs have not been measured against them there."""
