"""Exercise: one gradient step on the pseudo-loss (theta <- theta + alpha grad J).

Copy this file to my_optimizer.py in the folder you work in (the repository's root, say),
fill in the function, and check it from there:

    python -m experiments.bisect --exercise optimizer=my_optimizer:optimizer

Contract
--------
optimizer(loss, variables, lr) -> a graph op that takes one step when it is run

- loss:      a scalar float32 tensor to be minimised.
- variables: the list of the variables to change (the policy's): no other variable may move.
- lr:        the learning rate.

Any first-order method will do; the reference uses Adam.
"""
from blocs.tf1 import tf, tf1  # noqa: F401  (TensorFlow as the project imports it: tf.compat.v1 is tf1)


def optimizer(loss, variables, lr):
    raise NotImplementedError("an op that lowers the loss by one step over the given variables")
