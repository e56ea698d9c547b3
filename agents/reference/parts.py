"""The seven parts of the reference, each the plainest version of its signature, and the checks of what a part
returns (:func:`check_placeholders`, :func:`check_policy`, :func:`check_batch`), which the harness runs on
every part it is given and the exercises run on a learner's.

The graph parts (placeholders, policy, loss, optimizer) are written here; the numpy parts (collector, returns,
batching), the data that flows between parts and the checks that need no TensorFlow are in
:mod:`agents.reference.numpy_parts`, which imports no TensorFlow, and are imported here again: every part and
every check is a name of this module.

The seven signatures (N trajectories, T the longest, D the observation size, A the number of actions):

==============  ===================================================================================
placeholders    ``(observation_space, action_space) -> obj`` with tensors ``obs`` [N, T, D] float32,
                ``act`` [N, T] int32, ``q_values`` [N, T] float32, ``mask`` [N, T] float32
policy          ``(obs, act, num_actions, hidden_sizes) -> obj`` with ``logp`` [N, T] float32
                (log pi(act|obs)), ``action`` [N, T] int32 (a_t ~ pi(.|obs), sampled in the graph) and
                ``variables`` (the list of trainable variables)
loss            ``(logp, q_values, mask) -> scalar float32 tensor`` (the pseudo-loss to minimise)
optimizer       ``(loss, variables, lr) -> op`` that takes one gradient step when run
collector       ``(env, seed) -> obj`` with ``collect(act, batch_size) -> list of trajectories``, each a
                tuple ``(obs [L, D], act [L], rew [L], terminated, truncated)``; ``act(obs [n, D]) -> [n]``
returns         ``(rew [N, T], mask [N, T], gamma) -> weights [N, T]`` float (the reward-to-go)
batching        ``(trajectories, obs_dim) -> obj`` with numpy ``obs`` [N, T, D] float32, ``act`` [N, T]
                int, ``rew`` [N, T] float and ``mask`` [N, T] float32 (1 on real steps, 0 on padding)
==============  ===================================================================================

The names of the parts, in the bisect's default order, are :data:`agents.reference.names.PART_NAMES`.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import gymnasium as gym
import numpy as np

from agents.reference.numpy_parts import (Batch, Collector, PartError, Trajectory, as_trajectories,  # noqa: F401
                                          batching, blame, check_batch, returns)
from blocs import checks
from blocs.tf1 import tf, tf1


# --- placeholders -----------------------------------------------------------------------------------------

class Placeholders(NamedTuple):
    obs: tf.Tensor
    act: tf.Tensor
    q_values: tf.Tensor
    mask: tf.Tensor


def placeholders(observation_space: gym.spaces.Box, action_space: gym.spaces.Discrete) -> Placeholders:
    """The graph's inputs: a padded batch of N trajectories of T steps, and the weight of each step."""
    obs_dim = int(np.prod(observation_space.shape))
    with tf1.name_scope("inputs"):
        return Placeholders(
            obs=tf1.placeholder(tf.float32, [None, None, obs_dim], name="obs"),
            act=tf1.placeholder(tf.int32, [None, None], name="act"),
            q_values=tf1.placeholder(tf.float32, [None, None], name="q_values"),
            mask=tf1.placeholder(tf.float32, [None, None], name="mask"))


# --- policy -----------------------------------------------------------------------------------------------

class Policy(NamedTuple):
    logp: tf.Tensor
    action: tf.Tensor
    variables: list


def policy(obs: tf.Tensor, act: tf.Tensor, num_actions: int, hidden_sizes: Sequence[int]) -> Policy:
    """pi_theta(a|s): a tanh MLP giving logits; log pi of the fed actions, and actions sampled from pi."""
    with tf1.variable_scope("policy") as scope:
        obs_dim = int(obs.shape[-1])
        x = tf.reshape(obs, [-1, obs_dim])  # [N*T, D]: every step of every trajectory
        sizes = [obs_dim] + list(hidden_sizes)
        for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
            w = tf1.get_variable(f"w{i}", [n_in, n_out], initializer=tf1.glorot_uniform_initializer())
            b = tf1.get_variable(f"b{i}", [n_out], initializer=tf1.zeros_initializer())
            x = tf.tanh(tf.matmul(x, w) + b)
        w = tf1.get_variable("w_out", [sizes[-1], num_actions], initializer=tf1.glorot_uniform_initializer())
        b = tf1.get_variable("b_out", [num_actions], initializer=tf1.zeros_initializer())
        flat_logits = tf.matmul(x, w) + b  # [N*T, A]
        leading = tf.shape(obs)[:2]
        log_probs = tf.reshape(tf.nn.log_softmax(flat_logits), tf.concat([leading, [num_actions]], 0))
        logp = tf.reduce_sum(tf.one_hot(act, num_actions) * log_probs, axis=-1, name="logp")
        sampled = tf.random.categorical(flat_logits, 1, dtype=tf.int32)  # [N*T, 1]
        action = tf.reshape(sampled, leading, name="action")
        variables = tf1.trainable_variables(scope.name + "/")
    return Policy(logp=logp, action=action, variables=variables)


# --- loss -------------------------------------------------------------------------------------------------

def loss(logp: tf.Tensor, q_values: tf.Tensor, mask: tf.Tensor) -> tf.Tensor:
    """The pseudo-loss whose gradient is minus the policy-gradient estimate (padding masked out)."""
    with tf1.name_scope("loss"):
        return -tf.reduce_sum(mask * logp * tf.stop_gradient(q_values)) / tf.reduce_sum(mask)


# --- optimizer --------------------------------------------------------------------------------------------

def optimizer(loss_value: tf.Tensor, variables: list, lr: float) -> tf.Operation:
    """theta <- theta + alpha * grad J, with Adam."""
    with tf1.variable_scope("optimizer"):
        return tf1.train.AdamOptimizer(learning_rate=lr).minimize(loss_value, var_list=variables)


# --- honouring the signatures of the graph parts ----------------------------------------------------------

def check_placeholders(ph, obs_dim: int) -> None:
    """The placeholders part's output: ``obs`` [N, T, obs_dim] float32, ``act`` [N, T] int32, ``q_values`` and
    ``mask`` [N, T] float32; PartError otherwise."""
    with blame("placeholders"):
        checks.attributes("placeholders", ph, ("obs", "act", "q_values", "mask"))
        for name, shape, dtype in (("obs", (None, None, obs_dim), tf.float32), ("act", (None, None), tf.int32),
                                   ("q_values", (None, None), tf.float32), ("mask", (None, None), tf.float32)):
            checks.tensor(f"placeholders.{name}", getattr(ph, name), shape=shape, dtype=dtype)


def check_policy(pi) -> None:
    """The policy part's output: ``logp`` [N, T] float32, ``action`` [N, T] int32 and a non-empty list of
    ``variables``; PartError otherwise."""
    with blame("policy"):
        checks.attributes("policy", pi, ("logp", "action", "variables"))
        checks.tensor("policy.logp", pi.logp, shape=(None, None), dtype=tf.float32)
        checks.tensor("policy.action", pi.action, shape=(None, None), dtype=tf.int32)
    if not list(pi.variables) or not all(isinstance(v, tf.Variable) for v in pi.variables):
        got = str([type(v).__name__ for v in pi.variables])
        raise PartError("policy", f"policy.variables: expected a non-empty list of tf.Variable, got {got}",
                        "a non-empty list of tf.Variable", got)
