"""``value``: a learned state value V_phi(s_t) in scope ``value``, fitted by regression to the reward-to-go.

b = V_phi(s_t) is subtracted at step t. The fit has its own Adam optimizer (``value/adam``) and runs a fixed
number of full-batch steps per epoch, after the policy's step; the policy's weights use the predictions made
before that epoch's fit, so b does not depend on the trajectories it is subtracted from. The net sees the
observations the policy sees (normalised when ``normalize_obs``).
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from blocs import returns
from blocs.baselines.base import Baseline, PolicyGraph
from blocs.batch import PaddedBatch
from blocs.callables import SessionCallable
from blocs.metrics import BASELINE_VALUE, EXPLAINED_VARIANCE, VALUE_LOSS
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
                   lr: float, features: tf.Tensor | None = None) -> ValueFunction:
    """V_phi on ``features`` [N, T, D] (default: the ``obs`` placeholder; an MLP of its own, not shared with the
    policy), its loss and its fit op.

    The net runs on the real steps only (gathered by the mask), so padding costs nothing in the fit;
    ``predictions`` scatters V back to [N, T] with zeros on the padding.
    """
    with tf1.variable_scope("value") as scope:
        real = tf.where(mask > 0, name="real_steps_index")
        features = obs if features is None else features
        flat = mlp(tf.gather_nd(features, real, name="real_obs"), hidden_sizes, activation, 1)[:, 0]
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


class ValueBaseline(Baseline):
    name = "value"

    def __init__(self, hidden_sizes: Sequence[int], activation: str, lr: float, iters: int, gamma: float):
        self.hidden_sizes, self.activation, self.lr, self.iters, self.gamma = hidden_sizes, activation, lr, iters, gamma
        self.net: ValueFunction | None = None

    def build(self, graph: PolicyGraph) -> None:
        self.net = value_function(graph.inputs.obs, graph.inputs.mask, self.hidden_sizes, self.activation, self.lr,
                                  features=graph.observations)

    def graph_metrics(self) -> dict:  # V before this epoch's fit: the one that made the weights
        return {BASELINE_VALUE: self.net.mean_prediction, VALUE_LOSS: self.net.loss,
                EXPLAINED_VARIANCE: self.net.explained_variance}

    def histograms(self) -> dict:
        return {"value/predictions": tf.boolean_mask(self.net.predictions, self.net.mask > 0)}

    def start(self, session) -> None:
        feeds = [self.net.obs, self.net.mask]
        self._predict = SessionCallable(session, feeds, {"predictions": self.net.predictions})
        self._fit = SessionCallable(session, feeds + [self.net.targets], {}, targets=[self.net.fit_op])

    def predict(self, batch: PaddedBatch) -> np.ndarray:
        """[N, T] V(s_t) of the value net as it is now."""
        return self._predict(batch.obs, batch.mask)[0]

    def targets(self, batch: PaddedBatch) -> np.ndarray:
        """The regression targets: the reward-to-go, discounted by gamma."""
        return returns.reward_to_go(batch.rew, batch.mask, self.gamma).astype(np.float32)

    def weights(self, raw: np.ndarray, batch: PaddedBatch) -> np.ndarray:
        return raw - self.predict(batch) * batch.mask

    def feed_placeholders(self) -> tuple:
        return (self.net.targets,)

    def feed(self, batch: PaddedBatch) -> dict:
        return {self.net.targets: self.targets(batch)}

    def after_update(self, batch: PaddedBatch) -> None:
        """``iters`` full-batch Adam steps of V on the batch's reward-to-go."""
        targets = self.targets(batch)
        for _ in range(self.iters):
            self._fit(batch.obs, batch.mask, targets)


def make(config) -> ValueBaseline:
    return ValueBaseline(config.value_hidden_sizes, config.activation, config.value_lr, config.value_iters,
                         config.gamma)
