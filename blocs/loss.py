"""The masked REINFORCE pseudo-loss: its gradient is the (negated) policy-gradient estimate."""
from __future__ import annotations

from typing import NamedTuple

from blocs.errors import numerics_message
from blocs.tf1 import tf, tf1


class LossTerms(NamedTuple):
    total: tf.Tensor
    """The scalar that the optimizer minimises."""
    pseudo_loss: tf.Tensor
    """-sum(mask * logp * weights) / sum(mask); not a performance measure, only its gradient matters."""
    entropy: tf.Tensor
    """Mean policy entropy over the real steps (reported; optimised only with an entropy bonus)."""


def pseudo_loss(logp: tf.Tensor, q_values: tf.Tensor, mask: tf.Tensor, entropy: tf.Tensor,
                check_numerics: bool = True, entropy_coef: float = 0.0) -> LossTerms:
    """``-sum(mask * logp * stop_gradient(q_values)) / sum(mask)`` in scope ``loss``; with ``entropy_coef``
    > 0 the total minimised is that minus ``entropy_coef`` times the mean entropy (a bonus that keeps the
    policy from turning deterministic too early). At 0 the graph is the plain one, op for op.

    The mask zeroes the padded steps, so padding never reaches the gradient whatever values it holds.
    """
    with tf1.name_scope("loss"):
        steps = tf.maximum(tf.reduce_sum(mask), 1.0, name="real_steps")
        weights = tf.stop_gradient(q_values, name="weights")
        loss = tf.negative(tf.reduce_sum(mask * logp * weights) / steps, name="pseudo_loss")
        if check_numerics:
            loss = tf.debugging.check_numerics(loss, numerics_message("loss/pseudo_loss"))
        mean_entropy = tf.divide(tf.reduce_sum(mask * entropy), steps, name="mean_entropy")
        if entropy_coef > 0:
            total = tf.subtract(loss, entropy_coef * mean_entropy, name="total")
        else:
            total = tf.identity(loss, name="total")
    return LossTerms(total=total, pseudo_loss=loss, entropy=mean_entropy)
