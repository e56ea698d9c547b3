"""``mean``: subtract the batch's average return.

- On full-return weights: b = (1/N) sum_j r(tau_j), the essay's average return, subtracted from every step
  of every trajectory.
- On reward-to-go weights: b_t = the average of Q_hat[j, t] over the trajectories j that have a step t,
  subtracted at step t (at t = 0 with gamma = 1 this is the essay's average return).

b computed from the batch it is applied to correlates with that batch, which biases the gradient by O(1/N)
(for the full-return mean exactly: E[estimate] = (1 - 1/N) grad J). With ``leave_one_out`` trajectory i's b
comes from the other trajectories only, which is independent of trajectory i, so the estimate is unbiased.
"""
from __future__ import annotations

import numpy as np

from blocs.baselines.base import Baseline, masked_mean
from blocs.metrics import BASELINE_VALUE


class MeanBaseline(Baseline):
    name = "mean"
    leave_one_out = True
    fed_metrics = (BASELINE_VALUE,)

    def __init__(self, trajectory_level: bool, leave_one_out: bool = False):
        self.trajectory_level = trajectory_level
        self.use_leave_one_out = leave_one_out

    def weights(self, raw: np.ndarray, batch) -> np.ndarray:
        return mean_baseline(raw, batch, self.trajectory_level, self.use_leave_one_out)

    def batch_metrics(self, raw: np.ndarray, weights: np.ndarray, batch) -> dict:
        return {BASELINE_VALUE: masked_mean(raw - weights, batch.mask)}


def make(config) -> MeanBaseline:
    return MeanBaseline(trajectory_level=not config.reward_to_go, leave_one_out=config.baseline_leave_one_out)


def mean_baseline(weights: np.ndarray, batch, trajectory_level: bool, leave_one_out: bool = False) -> np.ndarray:
    """Subtract the batch average: of r(tau) if ``trajectory_level`` (full return), else of Q_hat[., t] per t."""
    return weights - mean_baseline_values(weights, batch.mask, trajectory_level, leave_one_out)


def mean_baseline_values(weights: np.ndarray, mask: np.ndarray, trajectory_level: bool,
                         leave_one_out: bool = False) -> np.ndarray:
    """[N, T] the b that :func:`mean_baseline` subtracts at each real step (0 on padding)."""
    mask = np.asarray(mask, np.float64)
    weights = np.asarray(weights, np.float64) * mask
    if trajectory_level:
        values = weights[:, :1] if weights.shape[1] else np.zeros((weights.shape[0], 1))
        total, count = values.sum(), float(values.shape[0])
    else:  # one average per time step, over the trajectories alive at that step
        values = weights
        total, count = weights.sum(axis=0, keepdims=True), mask.sum(axis=0, keepdims=True)
    if leave_one_out:
        others = count - 1.0
        b = np.divide(total - values, others, out=np.zeros(np.broadcast(values, others).shape),
                      where=others > 0)
    else:
        b = np.divide(total, count, out=np.zeros(np.shape(total)), where=count > 0) * np.ones_like(values)
    return b * mask
