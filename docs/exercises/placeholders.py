"""Exercise: the graph's inputs, fed with a padded batch at every update.

Copy this file to my_placeholders.py in the folder you work in (the repository's root, say),
fill in the function, and check it from there:

    python -m experiments.bisect --exercise placeholders=my_placeholders:placeholders

Contract
--------
placeholders(observation_space, action_space) -> an object with four tf.compat.v1 placeholders

- obs      [N, T, D] float32 (D = the size of a 1-D Box observation space)
- act      [N, T]    int32   (the index of a Discrete action)
- q_values [N, T]    float32 (the weight of each step)
- mask     [N, T]    float32 (1 on real steps, 0 on padding)

N (trajectories) and T (the longest one) change from batch to batch, so leave them unknown (None).
"""
from typing import NamedTuple

from blocs.tf1 import tf, tf1  # noqa: F401  (TensorFlow as the project imports it: tf.compat.v1 is tf1)


class Placeholders(NamedTuple):
    obs: object
    act: object
    q_values: object
    mask: object


def placeholders(observation_space, action_space) -> Placeholders:
    raise NotImplementedError("four tf1.placeholder tensors with the shapes and dtypes above")
