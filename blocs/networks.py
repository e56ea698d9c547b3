"""Dense layers from ``get_variable`` + ``matmul`` (``tf.compat.v1.layers`` is gone with Keras 3)."""
from __future__ import annotations

from typing import Sequence

from blocs.tf1 import tf, tf1

ACTIVATION_FNS = {
    "tanh": tf.tanh, "relu": tf.nn.relu, "elu": tf.nn.elu, "sigmoid": tf.sigmoid, "identity": tf.identity,
}


def dense(x: tf.Tensor, units: int, name: str, activation=None, kernel_scale: float = 1.0) -> tf.Tensor:
    """``activation(x @ kernel + bias)`` with variables ``<scope>/<name>/kernel`` and ``.../bias``."""
    with tf1.variable_scope(name):
        in_dim = int(x.shape[-1])
        kernel = tf1.get_variable("kernel", [in_dim, units], tf.float32,
                                  initializer=tf1.glorot_uniform_initializer() if kernel_scale == 1.0
                                  else tf1.orthogonal_initializer(kernel_scale))
        bias = tf1.get_variable("bias", [units], tf.float32, initializer=tf1.zeros_initializer())
        out = tf.matmul(x, kernel) + bias
        return activation(out) if activation is not None else out


def mlp(x: tf.Tensor, hidden_sizes: Sequence[int], activation: str, out_dim: int,
        out_scale: float = 1.0) -> tf.Tensor:
    """Hidden layers ``dense_0 ... dense_k`` with the named activation, then a linear ``out`` layer."""
    fn = ACTIVATION_FNS[activation]
    for i, units in enumerate(hidden_sizes):
        x = dense(x, units, f"dense_{i}", activation=fn)
    return dense(x, out_dim, "out", kernel_scale=out_scale)
