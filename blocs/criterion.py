"""The learning criterion: the moving average of the batch mean return over ``window`` epochs reaches ``goal``.

One epoch's batch mean return is noisy (a lucky batch can touch the goal once), so every command that asks
"did it learn?" averages over a window of epochs: the learning tests, the presets' targets, the bisect's
integration test, the sweep's final numbers and the plots' to-goal columns all use this one definition.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

WINDOW = 5
"""Epochs in the moving average, unless a criterion says otherwise."""


@dataclasses.dataclass(frozen=True)
class Criterion:
    """``window`` consecutive epochs whose mean batch return reaches ``goal`` (None: no goal, averages only)."""

    goal: float | None = None
    window: int = WINDOW

    def __post_init__(self) -> None:
        from blocs.errors import ConfigError

        if isinstance(self.window, bool) or not isinstance(self.window, int) or self.window < 1:
            raise ConfigError(f"invalid window={self.window!r}: must be an integer >= 1")
        if self.goal is not None and not math.isfinite(self.goal):
            raise ConfigError(f"invalid goal={self.goal!r}: must be finite")

    def first_epoch(self, returns) -> int | None:
        """Last epoch of the first full window whose mean reaches the goal, or None (also without a goal)."""
        returns = np.asarray(returns, dtype=np.float64)
        if self.goal is None or len(returns) < self.window:
            return None
        averages = np.convolve(returns, np.ones(self.window) / self.window, mode="valid")
        hits = np.nonzero(averages >= self.goal)[0]
        return int(hits[0]) + self.window - 1 if len(hits) else None

    def moving_average(self, returns) -> np.ndarray:
        """Trailing mean over up to ``window`` epochs (over fewer at the start)."""
        returns = np.asarray(returns, dtype=np.float64)
        sums = np.cumsum(returns)
        out = sums.copy()
        out[self.window:] = sums[self.window:] - sums[:-self.window]
        return out / np.minimum(np.arange(1, len(returns) + 1), self.window)

    def final_average(self, returns) -> float:
        """Mean of the last ``window`` epochs (of all of them when there are fewer); NaN for none."""
        last = list(returns)[-self.window:]
        return sum(last) / len(last) if last else float("nan")

    def describe(self) -> str:
        goal = "" if self.goal is None else f" >= {self.goal:g}"
        return f"{self.window}-epoch average{goal}"
