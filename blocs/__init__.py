"""Reusable building blocks of REINFORCE.

Each bloc either builds a piece of a ``tf.compat.v1`` graph (tensors in, tensors out) or transforms numpy
data. No bloc owns a ``Session``: the agent in :mod:`agents` does.
"""
