"""Exercise: the policy pi_theta(a|s), its log-probabilities, and actions sampled from it in the graph.

Copy this file to my_policy.py in the folder you work in (the repository's root, say),
fill in the function, and check it from there:

    python -m experiments.bisect --exercise policy=my_policy:policy

Contract
--------
policy(obs, act, num_actions, hidden_sizes) -> an object with logp, action and variables

- obs: [N, T, D] float32 tensor; act: [N, T] int32 tensor, the actions taken.
- num_actions: A, the size of the Discrete action space; hidden_sizes: the hidden layers of an MLP,
  e.g. (64,).
- logp:   [N, T] float32, log pi(act[i, t] | obs[i, t]): a log-probability, so pi(.|s) over the A actions
          sums to 1 in every state.
- action: [N, T] int32, one action drawn from pi(.|obs[i, t]) for every step, sampled in the graph.
- variables: the list of the trainable variables that logp depends on (and only those).

Build your variables with tf1.get_variable inside a tf1.variable_scope of your own.
"""
from typing import NamedTuple

from blocs.tf1 import tf, tf1  # noqa: F401  (TensorFlow as the project imports it: tf.compat.v1 is tf1)


class Policy(NamedTuple):
    logp: object
    action: object
    variables: list


def policy(obs, act, num_actions: int, hidden_sizes) -> Policy:
    raise NotImplementedError("an MLP's logits; log_softmax gathered at act; tf.random.categorical")
