"""Categorical policy head: logits from an MLP, in-graph sampling, log-prob of fed actions, entropy."""
from __future__ import annotations

from typing import NamedTuple, Sequence

from blocs.tf1 import tf, tf1
from blocs.networks import mlp


class CategoricalPolicy(NamedTuple):
    logits: tf.Tensor
    """[N, T, num_actions]."""
    logp: tf.Tensor
    """[N, T]: log pi(act|obs) of the fed actions."""
    entropy: tf.Tensor
    """[N, T]: entropy of pi(.|obs)."""
    variables: list
    """The trainable variables under ``policy/``."""
    layers: tuple = ()
    """The MLP's :class:`blocs.networks.DenseLayer` s in order (rows = the N*T flattened steps)."""


def categorical_policy(obs: tf.Tensor, act: tf.Tensor, num_actions: int, hidden_sizes: Sequence[int],
                       activation: str) -> CategoricalPolicy:
    """The policy network in variable scope ``policy``; obs [N, T, D] is flattened to [N*T, D] and back."""
    with tf1.variable_scope("policy") as scope:
        obs_dim = int(obs.shape[-1])
        leading = tf.shape(obs)[:2]
        layers = []
        flat_logits = mlp(tf.reshape(obs, [-1, obs_dim]), hidden_sizes, activation, num_actions, out_scale=0.01,
                          layers=layers)
        logits = tf.reshape(flat_logits, tf.concat([leading, [num_actions]], axis=0), name="logits")
        log_probs = tf.nn.log_softmax(logits, name="log_probs")
        logp = tf.reduce_sum(tf.one_hot(act, num_actions) * log_probs, axis=-1, name="logp")
        entropy = -tf.reduce_sum(tf.exp(log_probs) * log_probs, axis=-1, name="entropy")
        variables = tf1.get_collection(tf1.GraphKeys.TRAINABLE_VARIABLES, scope=scope.name + "/")
    return CategoricalPolicy(logits, logp, entropy, variables, tuple(layers))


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
