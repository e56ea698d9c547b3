"""Policy heads: categorical (Discrete actions) and diagonal Gaussian (1-D Box actions).

Each one builds an MLP in variable scope ``policy``, the log-prob of fed actions and the entropy; the
``sample_action`` scope draws actions in the graph from a stateless seed.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from blocs.errors import numerics_message
from blocs.tf1 import tf, tf1
from blocs.networks import mlp


class CategoricalPolicy(NamedTuple):
    logits: tf.Tensor
    """[N, T, num_actions], on every fed row: what acting samples from."""
    logp: tf.Tensor
    """[N, T]: log pi(act|obs) of the fed actions (0 on padding when the policy was given the mask)."""
    entropy: tf.Tensor
    """[N, T]: entropy of pi(.|obs) (0 on padding when the policy was given the mask)."""
    variables: list
    """The trainable variables under ``policy/``."""
    layers: tuple = ()
    """The MLP's :class:`blocs.networks.DenseLayer` s in order, as ``logp`` was computed: on the ``rows``."""
    rows: tf.Tensor | None = None
    """[M, 2] int64 (n, t) of the real steps the learning tensors ran on, row-major; None: all N*T rows."""
    learning_logits: tf.Tensor | None = None
    """The logits ``logp`` is computed from: [M, num_actions] at ``rows`` (``logits`` [N, T, num_actions]
    when the policy was built without the mask)."""


def categorical_policy(obs: tf.Tensor, act: tf.Tensor, num_actions: int, hidden_sizes: Sequence[int],
                       activation: str, check_numerics: bool = False,
                       mask: tf.Tensor | None = None) -> CategoricalPolicy:
    """The policy network in variable scope ``policy``; obs [N, T, D] is flattened to [N*T, D] and back.

    With ``mask`` ([N, T], 1 on real steps) the log-probabilities and entropies are computed by a second
    application of the same network, in ``policy/real_steps``, on the real steps only (gathered by the
    mask, scattered back to [N, T] with zeros on the padding): a padded batch is mostly padding early in
    training, and the update then costs what its real steps cost. ``logits`` stays the all-rows
    application, which acting feeds without a mask.

    With ``check_numerics`` a NaN or Inf in the logits stops the ``sess.run`` that computes them (acting or
    learning), with an error naming ``policy/logits``.
    """
    with tf1.variable_scope("policy") as scope:
        obs_dim = int(obs.shape[-1])
        leading = tf.shape(obs)[:2]
        layers = []
        flat_logits = mlp(tf.reshape(obs, [-1, obs_dim]), hidden_sizes, activation, num_actions, out_scale=0.01,
                          layers=layers)
        logits = tf.reshape(flat_logits, tf.concat([leading, [num_actions]], axis=0), name="logits")
        if check_numerics:
            logits = tf.debugging.check_numerics(logits, numerics_message("policy/logits"), name="checked_logits")
        rows, learning_logits, learning_act = None, logits, act
        if mask is not None:
            scope.reuse_variables()
            with tf1.name_scope("real_steps"):
                rows, real_obs, learning_act = _real_steps(obs, act, mask)
                layers = []
                learning_logits = mlp(real_obs, hidden_sizes, activation, num_actions, out_scale=0.01,
                                      layers=layers)
                if check_numerics:
                    learning_logits = tf.debugging.check_numerics(learning_logits, numerics_message("policy/logits"))
        log_probs = tf.nn.log_softmax(learning_logits, name="log_probs")
        logp = _at_steps(tf.reduce_sum(tf.one_hot(learning_act, num_actions) * log_probs, axis=-1), rows, mask,
                         "logp")
        entropy = _at_steps(-tf.reduce_sum(tf.exp(log_probs) * log_probs, axis=-1), rows, mask, "entropy")
        variables = tf1.get_collection(tf1.GraphKeys.TRAINABLE_VARIABLES, scope=scope.name + "/")
    return CategoricalPolicy(logits, logp, entropy, variables, tuple(layers), rows, learning_logits)


def _real_steps(obs: tf.Tensor, act: tf.Tensor, mask: tf.Tensor) -> tuple:
    """The (n, t) index of every real step, row-major, and the observations and actions at them."""
    rows = tf.where(mask > 0, name="rows")
    return rows, tf.gather_nd(obs, rows, name="real_obs"), tf.gather_nd(act, rows, name="real_act")


def _at_steps(values: tf.Tensor, rows: tf.Tensor | None, mask: tf.Tensor, name: str) -> tf.Tensor:
    """Per-step values as [N, T]: already so when ``rows`` is None, else the [M] values at ``rows``
    scattered into a tensor shaped like ``mask``, zeros on the padding."""
    if rows is None:
        return tf.identity(values, name=name)
    return tf.scatter_nd(rows, values, tf.shape(mask, out_type=tf.int64), name=name)


def sample_action(logits: tf.Tensor, seed: tf.Tensor) -> tf.Tensor:
    """[N, T] int32 actions drawn from the logits in scope ``sample_action``.

    Stateless sampling: the same (seed, logits) give the same actions in any Session, so a run's random
    stream depends only on the counter the agent feeds, not on how many sessions it has lived in.
    """
    with tf1.name_scope("sample_action"):
        num_actions = int(logits.shape[-1])
        flat = tf.reshape(logits, [-1, num_actions])
        draws = tf.random.stateless_categorical(flat, 1, seed=seed, dtype=tf.int32)
        return tf.reshape(draws, tf.shape(logits)[:2], name="action")


def mode_action(logits: tf.Tensor) -> tf.Tensor:
    """[N, T] int32: the most probable action."""
    with tf1.name_scope("sample_action"):
        return tf.argmax(logits, axis=-1, output_type=tf.int32, name="mode")


HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


class GaussianPolicy(NamedTuple):
    """A diagonal Gaussian over ``act_dim`` continuous actions: MLP mean, state-independent log-std."""

    mean: tf.Tensor
    """[N, T, act_dim], on every fed row: what acting samples around."""
    log_std: tf.Tensor
    """[act_dim]: the variable ``policy/log_std``, shared by every state."""
    logp: tf.Tensor
    """[N, T]: log pi(act|obs) of the fed actions, summed over the action dimensions (0 on padding when the
    policy was given the mask)."""
    entropy: tf.Tensor
    """[N, T]: entropy of pi(.|obs) (the same for every state, since the std does not depend on it)."""
    variables: list
    """The trainable variables under ``policy/``."""
    learning_mean: tf.Tensor | None = None
    """The mean ``logp`` is computed from: [M, act_dim] at the real steps (``mean`` when the policy was
    built without the mask)."""


def gaussian_policy(obs: tf.Tensor, act: tf.Tensor, act_dim: int, hidden_sizes: Sequence[int], activation: str,
                    log_std_init: float, mask: tf.Tensor | None = None) -> GaussianPolicy:
    """The Gaussian policy in variable scope ``policy``; ``act`` [N, T, act_dim] float32 is the raw sample.

    The log-probability is of the action as sampled, never of a clipped one: clipping to the action bounds
    is the collector's job, when the action is handed to the env. With ``mask`` the log-probabilities come
    from the real steps only, as in :func:`categorical_policy`.
    """
    with tf1.variable_scope("policy") as scope:
        obs_dim = int(obs.shape[-1])
        leading = tf.shape(obs)[:2]
        flat_mean = mlp(tf.reshape(obs, [-1, obs_dim]), hidden_sizes, activation, act_dim, out_scale=0.01)
        mean = tf.reshape(flat_mean, tf.concat([leading, [act_dim]], axis=0), name="mean")
        log_std = tf1.get_variable("log_std", [act_dim], tf.float32,
                                   initializer=tf1.constant_initializer(log_std_init))
        rows, learning_mean, learning_act = None, mean, act
        if mask is not None:
            scope.reuse_variables()
            with tf1.name_scope("real_steps"):
                rows, real_obs, learning_act = _real_steps(obs, act, mask)
                learning_mean = mlp(real_obs, hidden_sizes, activation, act_dim, out_scale=0.01)
        z = (learning_act - learning_mean) * tf.exp(-log_std)
        logp = _at_steps(tf.reduce_sum(-0.5 * tf.square(z) - log_std - HALF_LOG_2PI, axis=-1), rows, mask, "logp")
        per_step = tf.reduce_sum(log_std + 0.5 + HALF_LOG_2PI)
        entropy = tf.fill(leading, per_step, name="entropy")
        variables = tf1.get_collection(tf1.GraphKeys.TRAINABLE_VARIABLES, scope=scope.name + "/")
    return GaussianPolicy(mean, log_std, logp, entropy, variables, learning_mean)


def sample_gaussian_action(mean: tf.Tensor, log_std: tf.Tensor, seed: tf.Tensor) -> tf.Tensor:
    """[N, T, act_dim] float32 draws ``mean + std * noise`` in scope ``sample_action``, noise stateless-seeded."""
    with tf1.name_scope("sample_action"):
        noise = tf.random.stateless_normal(tf.shape(mean), seed=seed, dtype=tf.float32)
        return tf.add(mean, tf.exp(log_std) * noise, name="action")


def gaussian_mode_action(mean: tf.Tensor) -> tf.Tensor:
    """[N, T, act_dim]: the most probable action, the mean."""
    with tf1.name_scope("sample_action"):
        return tf.identity(mean, name="mode")
