"""The integration test's terms, in a module without TensorFlow: the reference's settings (:class:`Settings`),
the Config values that are its algorithm (:data:`ALGORITHM`), and what one seed gave (:class:`Result`). The
bisect's flags are checked into the settings, and the runs' results read back from the workers, in a process
that imports no TensorFlow for an exercise; :mod:`agents.reference.harness`, which trains with them, imports
these names again.
"""
from __future__ import annotations

import dataclasses

from agents.reference.names import REFERENCE_FIELDS
from blocs.config import Config
from blocs.criterion import Criterion


ALGORITHM = {"reward_to_go": True, "activation": "tanh", "normalize_obs": False, "baseline": "none",
             "normalize_advantages": False}
"""The Config values that are the reference's algorithm: it has no part for any other."""


@dataclasses.dataclass(frozen=True)
class Settings:
    """The integration test: what the reference takes from a :class:`blocs.config.Config`, and the pass
    criterion. ``experiments.bisect`` builds it from a preset and the preset's learning target."""

    env_id: str
    """gymnasium id, or ``package.module:EnvName-v0`` to import a module first."""
    epochs: int
    """Epoch budget of the criterion."""
    criterion: Criterion
    """The moving average of the batch mean return over ``criterion.window`` epochs must reach its goal."""
    batch_size: int
    """Minimum env steps per batch (complete trajectories)."""
    num_envs: int
    """Sub-environments of the vector env."""
    hidden_sizes: tuple
    """Hidden layers of the policy MLP."""
    lr: float
    """Adam learning rate."""
    gamma: float
    """Discount of the reward-to-go (1: undiscounted, as in the essay)."""
    checks: bool = True
    """Check every part's outputs each epoch (shapes, dtypes, mask, finiteness) with blocs.checks."""

    @classmethod
    def from_config(cls, config: Config, criterion: Criterion) -> "Settings":
        """The reference's settings from ``config`` (its :data:`~agents.reference.names.REFERENCE_FIELDS`;
        ``check_numerics`` gives ``checks``)."""
        return cls(**{name: getattr(config, name) for name in REFERENCE_FIELDS}, criterion=criterion,
                   checks=config.check_numerics)


@dataclasses.dataclass
class Result:
    """What one seed of the integration test gave."""

    seed: int
    passed: bool
    epoch: int | None
    """The epoch at which the moving average first reached the goal (0-based), or None."""
    best_average: float
    """The best moving average seen (over the epochs run)."""
    returns: list
    """Batch mean return of each epoch run."""
    seconds: float
    env_steps: int = 0
    """Env steps taken over the epochs run (every sub-env's, counted on the env like the returns)."""
    below: tuple | None = None
    """The criterion's floor ``(epochs, average)`` the run stopped at, failed, before its budget; None if it ran
    until it passed or to the end of its budget."""
