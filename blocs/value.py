"""A learned state value V_phi(s_t) in scope ``value``, fitted by regression to the reward-to-go.

The fit has its own Adam optimizer (``value/adam``) and runs a fixed number of full-batch steps per epoch;
the policy's weights use the predictions made before that epoch's fit, so b = V_phi(s_t) does not depend on
the trajectories it is subtracted from.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from blocs.batch import PaddedBatch
from blocs.networks import mlp
from blocs.tf1 import tf, tf1


class ValueFunction(NamedTuple):
    predictions: tf.Tensor
    """[N, T] V_phi(s_t)."""
    targets: tf.Tensor
    """[N, T] float32 placeholder ``value/targets``: the reward-to-go to regress on."""
    loss: tf.Tensor
    """Mean squared error over the real steps."""
    explained_variance: tf.Tensor
    """1 - Var(targets - V) / Var(targets) over the real steps: 1 is perfect, 0 is no better than a constant."""
    mean_prediction: tf.Tensor
    """Mean of V over the real steps (the average b subtracted)."""
    fit_op: tf.Operation
    """One Adam step on ``loss``."""
    variables: list
    obs: tf.Tensor
    mask: tf.Tensor

    def feed(self, batch: PaddedBatch, targets: np.ndarray | None = None) -> dict:
        feed = {self.obs: batch.obs, self.mask: batch.mask}
        if targets is not None:
            feed[self.targets] = targets
        return feed


def value_function(obs: tf.Tensor, mask: tf.Tensor, hidden_sizes: Sequence[int], activation: str,
                   lr: float) -> ValueFunction:
    """V_phi on obs [N, T, D] (an MLP of its own, not shared with the policy), its loss and its fit op.

    The net runs on the real steps only (gathered by the mask), so padding costs nothing in the fit;
    ``predictions`` scatters V back to [N, T] with zeros on the padding.
    """
    with tf1.variable_scope("value") as scope:
        real = tf.where(mask > 0, name="real_steps_index")
        flat = mlp(tf.gather_nd(obs, real, name="real_obs"), hidden_sizes, activation, 1)[:, 0]
        predictions = tf.scatter_nd(real, flat, tf.shape(mask, out_type=tf.int64), name="predictions")
        variables = tf1.get_collection(tf1.GraphKeys.TRAINABLE_VARIABLES, scope=scope.name + "/")
        targets = tf1.placeholder(tf.float32, [None, None], name="targets")
        real_targets = tf.gather_nd(targets, real, name="real_targets")
        loss = tf.reduce_mean(tf.square(real_targets - flat), name="loss")
        explained = tf.subtract(1.0, tf.math.divide_no_nan(_variance(real_targets - flat), _variance(real_targets)),
                                name="explained_variance")
        mean_prediction = tf.reduce_mean(flat, name="mean_prediction")
        opt = tf1.train.AdamOptimizer(learning_rate=lr, name="adam")
        fit_op = opt.minimize(loss, var_list=variables, name="fit_op")
    return ValueFunction(predictions, targets, loss, explained, mean_prediction, fit_op, variables, obs, mask)


def _variance(x: tf.Tensor) -> tf.Tensor:
    return tf.reduce_mean(tf.square(x - tf.reduce_mean(x)))
