"""Baselines behind one signature, ``weights = baseline(weights, batch)``, and advantage normalisation.

Each baseline takes the [N, T] weights of the chosen estimator (reward-to-go or full return, already
discounted and zero on padding) and returns them with b subtracted on the real steps:

- ``none``: the weights unchanged.
- ``mean`` on full-return weights: b = (1/N) sum_j r(tau_j), the essay's average return, subtracted from
  every step of every trajectory.
- ``mean`` on reward-to-go weights: b_t = the average of Q_hat[j, t] over the trajectories j that have a
  step t, subtracted at step t (at t = 0 with gamma = 1 this is the essay's average return).
- ``value``: b = V_phi(s_t), a learned state value (:mod:`blocs.value`), subtracted at step t.
- ``optimal`` acts per parameter component on the gradient, not on the weights (:func:`optimal_baseline`
  in the graph); its weights-side function is the identity.

b computed from the batch it is applied to correlates with that batch, which biases the gradient by O(1/N)
(for the full-return mean exactly: E[estimate] = (1 - 1/N) grad J). With ``leave_one_out`` trajectory i's b
comes from the other trajectories only, which is independent of trajectory i, so the estimate is unbiased.
"""
from __future__ import annotations

from typing import Callable, NamedTuple, Sequence

import numpy as np

from blocs.batch import PaddedBatch
from blocs.networks import DenseLayer
from blocs.per_trajectory import PerTrajectoryGradients, per_trajectory_gradients
from blocs.tf1 import tf, tf1

Baseline = Callable[[np.ndarray, PaddedBatch], np.ndarray]

NORMALIZE_EPS = 1e-8
"""Added to the std when normalising advantages, so a batch of equal weights does not divide by zero."""
LOO_RELATIVE_FLOOR = 1e-9
"""Leave-one-out optimal baseline: where the others' sum of g^2 is below this fraction of the whole
batch's (one trajectory carries the component alone), b is 0 rather than a ratio of rounding errors."""


def no_baseline(weights: np.ndarray, batch: PaddedBatch) -> np.ndarray:
    return weights


def mean_baseline(weights: np.ndarray, batch: PaddedBatch, trajectory_level: bool,
                  leave_one_out: bool = False) -> np.ndarray:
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


class ValueBaseline:
    """Subtract V_phi(s_t); ``predict(batch)`` returns the [N, T] predictions of the current value net."""

    def __init__(self, predict: Callable[[PaddedBatch], np.ndarray]):
        self.predict = predict

    def __call__(self, weights: np.ndarray, batch: PaddedBatch) -> np.ndarray:
        return weights - self.predict(batch) * batch.mask


def make_baseline(name: str, trajectory_level: bool, leave_one_out: bool = False,
                  predict: Callable[[PaddedBatch], np.ndarray] | None = None) -> Baseline:
    """The weights-side function of the named baseline (``optimal`` is the identity here: see the module)."""
    if name in ("none", "optimal"):
        return no_baseline
    if name == "mean":
        return lambda weights, batch: mean_baseline(weights, batch, trajectory_level, leave_one_out)
    if name == "value":
        assert predict is not None, "baseline 'value' needs the value net's predict function"
        return ValueBaseline(predict)
    raise ValueError(f"unknown baseline {name!r}")


def normalize_advantages(weights: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(w - mean) / (std + eps) with mean and std over the real steps; padding stays 0."""
    real = np.asarray(mask) > 0
    values = weights[real]
    if values.size == 0:
        return weights
    out = (weights - values.mean()) / (values.std() + NORMALIZE_EPS)
    return (out * mask).astype(weights.dtype)


def masked_mean(values: np.ndarray, mask: np.ndarray) -> float:
    steps = float(np.sum(mask))
    return float(np.sum(values * mask) / steps) if steps else 0.0


# --- the optimal baseline, in the graph ----------------------------------------------------------------------

class OptimalBaseline(NamedTuple):
    b: tf.Tensor
    """float64 baseline per parameter component: [P], or [N, P] with leave-one-out."""
    mean_b: tf.Tensor
    """Scalar float32: b averaged over the components (and trajectories), for ``baseline/value``."""
    estimate_sum: tf.Tensor
    """[P] float64: sum_i (G_i - b * g_i), the policy-gradient estimate times N (ascent direction)."""
    weighted_sum: tf.Tensor
    """[P] float64: sum_i G_i, the same estimate without the baseline."""
    per_trajectory: PerTrajectoryGradients
    """g_i and G_i, [N, P] each."""


def optimal_baseline(layers: Sequence[DenseLayer], logp: tf.Tensor, mask: tf.Tensor, weights: tf.Tensor,
                     variables: Sequence[tf.Variable], leave_one_out: bool = False,
                     rows: tf.Tensor | None = None) -> OptimalBaseline:
    """b_k = sum_i g_ik G_ik / sum_i g_ik^2 per parameter component k, in scope ``baseline``.

    g_i = grad log pi(tau_i) (the score of trajectory i) and G_i = sum_t w_it grad log pi(a_t|s_t) (its
    weighted gradient), both from :func:`blocs.per_trajectory.per_trajectory_gradients`. b_k minimises the
    variance of component k of (G_i - b_k g_i), whose mean does not depend on b because E[g] = 0. With
    full-return weights G_i = g_i r(tau_i), so b_k is the essay's E[g_k^2 r] / E[g_k^2]; with reward-to-go
    weights it is the same minimisation for that estimator. Statistics are in float64: the leave-one-out
    sums subtract nearly equal numbers.
    """
    with tf1.name_scope("baseline"):
        per_trajectory = per_trajectory_gradients(layers, logp, mask, weights, variables, rows)
        g = tf.cast(per_trajectory.score, tf.float64, name="score")
        big_g = tf.cast(per_trajectory.weighted, tf.float64, name="weighted")
        gg_terms, cross_terms = g * g, g * big_g
        gg = tf.reduce_sum(gg_terms, axis=0, name="sum_g2")
        cross = tf.reduce_sum(cross_terms, axis=0, name="sum_gG")
        if leave_one_out:
            others_gg = gg[None, :] - gg_terms
            usable = others_gg > LOO_RELATIVE_FLOOR * gg[None, :]
            b = tf.where(usable, tf.math.divide_no_nan(cross[None, :] - cross_terms, others_gg),
                         tf.zeros_like(others_gg), name="b")
        else:
            b = tf.math.divide_no_nan(cross, gg, name="b")
        estimate_sum = tf.reduce_sum(big_g - b * g, axis=0, name="estimate_sum")
        weighted_sum = tf.reduce_sum(big_g, axis=0, name="weighted_sum")
        mean_b = tf.cast(tf.reduce_mean(b), tf.float32, name="mean_b")
    return OptimalBaseline(b=b, mean_b=mean_b, estimate_sum=estimate_sum, weighted_sum=weighted_sum,
                           per_trajectory=per_trajectory)
