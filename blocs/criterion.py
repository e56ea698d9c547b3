"""The learning criterion: the moving average of the batch mean return over ``window`` epochs reaches ``goal``.

One epoch's batch mean return is noisy (a lucky batch can touch the goal once), so every command that asks
"did it learn?" averages over a window of epochs: the learning tests, the presets' targets, the bisect's
integration test, the sweep's final numbers and the plots' to-goal columns all use this one definition.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from blocs.errors import ConfigError

WINDOW = 5
"""Epochs in the moving average, unless a criterion says otherwise."""


@dataclasses.dataclass(frozen=True)
class Criterion:
    """``window`` consecutive epochs whose mean batch return reaches ``goal`` (None: no goal, averages only).

    ``floors`` are the milestones on the way, for a run that stops as soon as its verdict is known (the bisect's
    learning check): ``(epochs, average)`` pairs, each saying that a run whose best moving average after
    ``epochs`` epochs is below ``average`` has failed. They are measured for one setting of the training (the
    reference's runs on many seeds all clear them with room), so they hold only for that setting."""

    goal: float | None = None
    window: int = WINDOW
    floors: tuple = ()

    def __post_init__(self) -> None:
        if isinstance(self.window, bool) or not isinstance(self.window, int) or self.window < 1:
            raise ConfigError(f"invalid window={self.window!r}: must be an integer >= 1")
        if self.goal is not None and not math.isfinite(self.goal):
            raise ConfigError(f"invalid goal={self.goal!r}: must be finite")
        for epochs, average in self.floors:
            if not (isinstance(epochs, int) and epochs >= self.window and math.isfinite(average)):
                raise ConfigError(f"invalid floor ({epochs!r}, {average!r}): needs at least {self.window} epochs "
                                  f"(the window) and a finite average")

    def below_floor(self, epochs: int, best: float) -> tuple | None:
        """The floor (epochs, average) that a run with best moving average ``best`` after ``epochs`` epochs fails
        (a NaN best, no full window of finite returns, fails it too), or None."""
        for floor in self.floors:
            if floor[0] == epochs and not best >= floor[1]:
                return floor
        return None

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

    def describe_floors(self) -> str:
        """The floors as a clause to end a sentence with ("" without floors)."""
        if not self.floors:
            return ""
        floors = " or ".join(f"{average:g} after {epochs} epochs" for epochs, average in self.floors)
        return f"; a run whose best average is below {floors} stops there, failed"


SOLVED_EPISODES = 100
"""Gym's "solved": the mean return of this many consecutive completed episodes reaches the env's threshold."""


class Solved:
    """Gym's criterion, episode by episode: the env steps at which the mean return of the last
    :data:`SOLVED_EPISODES` completed episodes first reached ``threshold`` (the env spec's
    ``reward_threshold``; None: the env has none, and no run of it is ever solved).

    Episodes are taken in the order of each batch's trajectories, and an episode's env steps are those of the
    batches before it plus the lengths of the episodes up to it in its own batch: the steps of the data
    that was complete when the criterion held. :meth:`state` and :meth:`from_state` carry it over a resume.
    """

    def __init__(self, threshold: float | None, returns=(), env_steps: int | None = None):
        self.threshold = threshold
        self.returns = [float(r) for r in returns][-SOLVED_EPISODES:]
        """The returns of the last (up to) 100 completed episodes, oldest first."""
        self.env_steps = env_steps
        """Env steps at which the run was first solved; None until then."""

    def observe(self, returns, lengths, steps_before: int) -> None:
        """The trajectories of one batch (returns and lengths, in the batch's order), after ``steps_before``
        env steps of earlier batches."""
        ends = steps_before + np.cumsum(np.asarray(lengths, dtype=np.int64))
        window = list(self.returns)
        for ret, end in zip(np.asarray(returns, dtype=np.float64), ends):
            window.append(float(ret))
            if len(window) > SOLVED_EPISODES:
                window.pop(0)
            if self.env_steps is None and self.threshold is not None and len(window) == SOLVED_EPISODES \
                    and math.fsum(window) / SOLVED_EPISODES >= self.threshold:
                self.env_steps = int(end)
        self.returns = window

    @property
    def mean_return(self) -> float:
        """The mean return of the last 100 completed episodes (of all of them while there are fewer)."""
        return math.fsum(self.returns) / len(self.returns) if self.returns else 0.0

    @property
    def solved_at(self) -> float:
        """:attr:`env_steps` as a progress-row number: NaN while unsolved."""
        return float("nan") if self.env_steps is None else float(self.env_steps)

    def state(self) -> dict:
        return {"returns": list(self.returns), "solved_env_steps": self.env_steps}

    @classmethod
    def from_state(cls, threshold: float | None, state: dict | None) -> "Solved":
        """From :meth:`state`; a checkpoint written before the criterion was kept has none: the window starts
        empty, as it does at epoch 0."""
        state = state or {}
        return cls(threshold, state.get("returns", ()), state.get("solved_env_steps"))
