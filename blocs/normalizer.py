"""Running mean/std observation normalisation, as graph variables so the ``Saver`` checkpoint holds it.

The statistics are non-trainable variables in scope ``obs_normalizer``; the policy sees
``clip((obs - mean) / sqrt(var + eps), -CLIP, CLIP)``. ``update`` folds the real steps of a batch into the
running moments (Chan et al.'s parallel formula, so the order of batches does not matter). The agent runs
it after the gradient step, so the batch's log-probabilities are computed with the statistics that sampled it.
"""
from __future__ import annotations

from typing import NamedTuple

from blocs.tf1 import tf, tf1

VAR_EPSILON = 1e-8
"""Added to the variance before the square root, so a constant observation component does not divide by 0."""
CLIP = 10.0
"""Normalised observations are clipped to [-CLIP, CLIP]."""


class ObsNormalizer(NamedTuple):
    normalized: tf.Tensor
    """[N, T, obs_dim] float32: what the policy sees."""
    update: tf.Operation
    """Folds the real steps (mask 1) of the fed obs into the running moments."""
    mean: tf.Variable
    """[obs_dim] float64."""
    var: tf.Variable
    """[obs_dim] float64."""
    count: tf.Variable
    """[] float64: observations folded in so far."""


def observation_normalizer(obs: tf.Tensor, mask: tf.Tensor) -> ObsNormalizer:
    obs_dim = int(obs.shape[-1])
    with tf1.variable_scope("obs_normalizer"):
        kw = dict(dtype=tf.float64, trainable=False)
        mean = tf1.get_variable("mean", [obs_dim], initializer=tf1.zeros_initializer(), **kw)
        var = tf1.get_variable("var", [obs_dim], initializer=tf1.ones_initializer(), **kw)
        count = tf1.get_variable("count", [], initializer=tf1.zeros_initializer(), **kw)
        normalized = normalize(obs, mean, var, name="normalized")

        real = tf.cast(tf.boolean_mask(obs, mask > 0), tf.float64)
        batch_count = tf.cast(tf.shape(real)[0], tf.float64)
        batch_mean, batch_var = tf.nn.moments(real, axes=[0])
        total = count + batch_count
        delta = batch_mean - mean
        new_mean = mean + delta * batch_count / total
        new_var = (var * count + batch_var * batch_count + tf.square(delta) * count * batch_count / total) / total
        with tf.control_dependencies([new_mean, new_var]):
            update = tf.group(tf1.assign(mean, new_mean), tf1.assign(var, new_var), tf1.assign(count, total),
                              name="update")
    return ObsNormalizer(normalized, update, mean, var, count)


def normalize(obs: tf.Tensor, mean: tf.Variable, var: tf.Variable, name: str) -> tf.Tensor:
    """``clip((obs - mean) / sqrt(var + eps), -CLIP, CLIP)``, the statistics cast to float32."""
    std = tf.sqrt(tf.cast(var, tf.float32) + VAR_EPSILON)
    return tf.clip_by_value((obs - tf.cast(mean, tf.float32)) / std, -CLIP, CLIP, name=name)
