"""Policy heads: categorical (Discrete actions) and diagonal Gaussian (1-D Box actions).

Each head builds an MLP in variable scope ``policy`` and, for the fed actions, the essay's log pi(a_t|s_t)
and the entropy of pi(.|s_t). The ``sample_action`` scope draws actions in the graph from a stateless seed.
This is the plain computation, on every row of the padded batch; :mod:`blocs.fast_paths` computes the same
numbers on the real steps only.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from blocs.errors import numerics_message
from blocs.networks import mlp
from blocs.tf1 import tf, tf1

OUT_SCALE = 0.01
"""Scale of the output layer's orthogonal initialiser: the first policy is close to uniform (or to mean 0)."""
HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


class CategoricalPolicy(NamedTuple):
    logits: tf.Tensor
    """[N, T, num_actions]: what acting samples from."""
    logp: tf.Tensor
    """[N, T]: log pi(act|obs) of the fed actions."""
    entropy: tf.Tensor
    """[N, T]: entropy of pi(.|obs)."""
    variables: list
    """The trainable variables under ``policy/``."""
    layers: tuple
    """The MLP's :class:`blocs.networks.DenseLayer` s, in order, as ``logp`` was computed (for per-trajectory
    gradients)."""


class GaussianPolicy(NamedTuple):
    """A diagonal Gaussian over ``act_dim`` continuous actions: MLP mean, state-independent log-std."""

    mean: tf.Tensor
    """[N, T, act_dim]: what acting samples around."""
    log_std: tf.Tensor
    """[act_dim]: the variable ``policy/log_std``, shared by every state."""
    logp: tf.Tensor
    """[N, T]: log pi(act|obs) of the fed actions, summed over the action dimensions."""
    entropy: tf.Tensor
    """[N, T]: entropy of pi(.|obs) (the same for every state, since the std does not depend on it)."""
    variables: list
    """The trainable variables under ``policy/``."""
    layers: tuple
    """The mean MLP's :class:`blocs.networks.DenseLayer` s, as ``logp`` was computed."""


def categorical_policy(obs: tf.Tensor, act: tf.Tensor, num_actions: int, hidden_sizes: Sequence[int],
                       activation: str, check_numerics: bool = False) -> CategoricalPolicy:
    """$\\pi_\\theta(a \\mid s) = \\mathrm{softmax}(\\mathrm{MLP}(s))$ in variable scope ``policy``; obs [N, T, D], act
    [N, T] int32.

    With ``check_numerics`` a NaN or Inf in the logits stops the ``sess.run`` that computes them (acting or
    learning), with an error naming ``policy/logits``.
    """
    with tf1.variable_scope("policy") as scope:
        layers: list = []
        logits = policy_network(obs, hidden_sizes, activation, num_actions, "logits", check_numerics, layers)
        log_probs = tf.nn.log_softmax(logits, name="log_probs")
        logp = tf.identity(categorical_logp(log_probs, act), name="logp")
        entropy = tf.identity(categorical_entropy(log_probs), name="entropy")
        variables = trainable_variables(scope)
    return CategoricalPolicy(logits, logp, entropy, variables, tuple(layers))


def gaussian_policy(obs: tf.Tensor, act: tf.Tensor, act_dim: int, hidden_sizes: Sequence[int], activation: str,
                    log_std_init: float, check_numerics: bool = False) -> GaussianPolicy:
    """N(MLP(s), exp(log_std)^2) in variable scope ``policy``; ``act`` [N, T, act_dim] float32 is the raw sample.

    The log-probability is of the action as sampled, never of a clipped one: clipping to the action bounds
    is the collector's job, when the action is handed to the env. With ``check_numerics`` a NaN or Inf in
    the mean stops the ``sess.run`` that computes it, with an error naming ``policy/mean``.
    """
    with tf1.variable_scope("policy") as scope:
        layers: list = []
        mean = policy_network(obs, hidden_sizes, activation, act_dim, "mean", check_numerics, layers)
        log_std = log_std_variable(act_dim, log_std_init)
        logp = tf.identity(gaussian_logp(act, mean, log_std), name="logp")
        entropy = gaussian_entropy(log_std, tf.shape(obs)[:2])
        variables = trainable_variables(scope)
    return GaussianPolicy(mean, log_std, logp, entropy, variables, tuple(layers))


# --- the pieces both heads (and blocs.fast_paths) are made of ---------------------------------------------------

def policy_network(obs: tf.Tensor, hidden_sizes: Sequence[int], activation: str, out_dim: int, name: str,
                   check_numerics: bool = False, layers: list | None = None) -> tf.Tensor:
    """The MLP on every row: obs [N, T, D] flattened to [N*T, D], the output reshaped to [N, T, out_dim]."""
    obs_dim = int(obs.shape[-1])
    leading = tf.shape(obs)[:2]
    flat = mlp(tf.reshape(obs, [-1, obs_dim]), hidden_sizes, activation, out_dim, out_scale=OUT_SCALE,
               layers=layers)
    out = tf.reshape(flat, tf.concat([leading, [out_dim]], axis=0), name=name)
    return checked(out, f"policy/{name}") if check_numerics else out


def checked(tensor: tf.Tensor, name: str) -> tf.Tensor:
    """``tensor``, with a NaN/Inf check whose error names ``name``."""
    return tf.debugging.check_numerics(tensor, numerics_message(name))


def categorical_logp(log_probs: tf.Tensor, act: tf.Tensor) -> tf.Tensor:
    """$\\log \\pi_\\theta(a \\mid s)$ of the fed actions: the entry of ``log_probs`` (log-softmax of the logits)
    at ``act``."""
    return tf.reduce_sum(tf.one_hot(act, int(log_probs.shape[-1])) * log_probs, axis=-1)


def categorical_entropy(log_probs: tf.Tensor) -> tf.Tensor:
    """-sum_a pi(a|s) log pi(a|s)."""
    return -tf.reduce_sum(tf.exp(log_probs) * log_probs, axis=-1)


def log_std_variable(act_dim: int, log_std_init: float) -> tf.Variable:
    return tf1.get_variable("log_std", [act_dim], tf.float32, initializer=tf1.constant_initializer(log_std_init))


def gaussian_logp(act: tf.Tensor, mean: tf.Tensor, log_std: tf.Tensor) -> tf.Tensor:
    """sum_i log N(act_i; mean_i, std_i^2) over the action dimensions."""
    z = (act - mean) * tf.exp(-log_std)
    return tf.reduce_sum(-0.5 * tf.square(z) - log_std - HALF_LOG_2PI, axis=-1)


def gaussian_entropy(log_std: tf.Tensor, leading: tf.Tensor) -> tf.Tensor:
    """sum_i (log std_i + 1/2 + log(2 pi)/2), the same at every step: filled into shape ``leading`` ([N, T])."""
    return tf.fill(leading, tf.reduce_sum(log_std + 0.5 + HALF_LOG_2PI), name="entropy")


def trainable_variables(scope) -> list:
    return tf1.get_collection(tf1.GraphKeys.TRAINABLE_VARIABLES, scope=scope.name + "/")


# --- acting ------------------------------------------------------------------------------------------------------

class Actions(NamedTuple):
    """The two ways of acting, both in scope ``sample_action``."""

    sampled: tf.Tensor
    """``sample_action/action``: a ~ pi(.|s), stateless-seeded."""
    mode: tf.Tensor
    """``sample_action/mode``: the most probable action."""


def policy_actions(policy: CategoricalPolicy | GaussianPolicy, seed: tf.Tensor) -> Actions:
    """A sampled and a most probable action per fed row, in one ``sample_action`` scope."""
    with tf1.name_scope("sample_action"):
        if isinstance(policy, CategoricalPolicy):
            return Actions(_sample_categorical(policy.logits, seed),
                           tf.argmax(policy.logits, axis=-1, output_type=tf.int32, name="mode"))
        return Actions(_sample_gaussian(policy.mean, policy.log_std, seed), tf.identity(policy.mean, name="mode"))


def sample_action(logits: tf.Tensor, seed: tf.Tensor) -> tf.Tensor:
    """[N, T] int32 actions drawn from the logits in scope ``sample_action``.

    Stateless sampling: the same (seed, logits) give the same actions in any Session, so a run's random
    stream depends only on the counter the agent feeds, not on how many sessions it has lived in.
    """
    with tf1.name_scope("sample_action"):
        return _sample_categorical(logits, seed)


def _sample_categorical(logits: tf.Tensor, seed: tf.Tensor) -> tf.Tensor:
    num_actions = int(logits.shape[-1])
    flat = tf.reshape(logits, [-1, num_actions])
    draws = tf.random.stateless_categorical(flat, 1, seed=seed, dtype=tf.int32)
    return tf.reshape(draws, tf.shape(logits)[:2], name="action")


def _sample_gaussian(mean: tf.Tensor, log_std: tf.Tensor, seed: tf.Tensor) -> tf.Tensor:
    """[N, T, act_dim] float32 draws ``mean + std * noise``, the noise stateless-seeded."""
    noise = tf.random.stateless_normal(tf.shape(mean), seed=seed, dtype=tf.float32)
    return tf.add(mean, tf.exp(log_std) * noise, name="action")
