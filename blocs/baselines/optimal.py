"""``optimal``: the essay's variance-minimising baseline, one b per parameter component, on the gradient.

b_k = sum_i g_ik G_ik / sum_i g_ik^2 for each component k of the policy parameters, where g_i = grad log
pi(tau_i) is the score of trajectory i and G_i = sum_t w_it grad log pi(a_t|s_t) its weighted gradient (both
from :func:`blocs.per_trajectory.per_trajectory_gradients`). b_k minimises the variance of component k of
(G_i - b_k g_i), whose mean does not depend on b because E[g] = 0. With full-return weights G_i = g_i r(tau_i),
so b_k is the essay's E[g_k^2 r] / E[g_k^2]; with reward-to-go weights it is the same minimisation for that
estimator. Since b differs per component it cannot be folded into the per-step weights: the baseline
replaces the loss's gradient (``policy_gradients``) and leaves the weights alone.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

from blocs.baselines.base import Baseline, PolicyGraph
from blocs.errors import UsageError
from blocs.metrics import BASELINE_VALUE
from blocs.networks import DenseLayer
from blocs.per_trajectory import PerTrajectoryGradients, per_trajectory_gradients, unflatten
from blocs.policy import CategoricalPolicy
from blocs.tf1 import tf, tf1

LOO_RELATIVE_FLOOR = 1e-9
"""Leave-one-out: where the others' sum of g^2 is below this fraction of the whole batch's (one trajectory
carries the component alone), b is 0 rather than a ratio of rounding errors."""


class OptimalBaselineGraph(NamedTuple):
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


class OptimalBaseline(Baseline):
    name = "optimal"
    leave_one_out = True
    acts_on_gradient = True

    def __init__(self, leave_one_out: bool = False):
        self.use_leave_one_out = leave_one_out
        self.graph: OptimalBaselineGraph | None = None
        self.loss_gradients: list | None = None
        """d loss / d variable with b, one per policy variable: what the optimizer applies."""

    def policy_gradients(self, graph: PolicyGraph) -> list:
        """d loss / d variable with the per-component b: -(1/steps) sum_i (G_i - b g_i), the loss's normaliser."""
        if not isinstance(graph.policy, CategoricalPolicy):
            raise UsageError("baseline=optimal needs per-trajectory gradients, built for the categorical policy "
                             "only; this env has continuous actions: use baseline mean or value")
        inputs = graph.inputs
        self.graph = optimal_baseline(graph.policy.layers, graph.policy.logp, inputs.mask, inputs.q_values,
                                      graph.policy.variables, self.use_leave_one_out, rows=graph.rows)
        with tf1.name_scope("baseline/"):  # re-enter the scope: the gradient of the loss, same normaliser
            steps = tf.maximum(tf.reduce_sum(inputs.mask), 1.0)
            loss_gradient = tf.cast(-self.graph.estimate_sum, tf.float32) / steps
            self.loss_gradients = unflatten(loss_gradient, graph.policy.variables)
        return self.loss_gradients

    def graph_metrics(self) -> dict:
        return {BASELINE_VALUE: self.graph.mean_b}

    def histograms(self) -> dict:
        return {"baseline/optimal_b": tf.cast(self.graph.b, tf.float32)}


def make(config) -> OptimalBaseline:
    return OptimalBaseline(leave_one_out=config.baseline_leave_one_out)


def optimal_baseline(layers: Sequence[DenseLayer], logp: tf.Tensor, mask: tf.Tensor, weights: tf.Tensor,
                     variables: Sequence[tf.Variable], leave_one_out: bool = False,
                     rows: tf.Tensor | None = None) -> OptimalBaselineGraph:
    """b, the estimate with and without it, in scope ``baseline`` (see the module). Statistics are in
    float64: the leave-one-out sums subtract nearly equal numbers."""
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
    return OptimalBaselineGraph(b=b, mean_b=mean_b, estimate_sum=estimate_sum, weighted_sum=weighted_sum,
                                per_trajectory=per_trajectory)
