"""Dense layers from ``get_variable`` + ``matmul`` (``tf.compat.v1.layers`` is gone with Keras 3)."""
from __future__ import annotations

from typing import NamedTuple, Sequence

from blocs.tf1 import tf, tf1

ACTIVATION_FNS = {
    "tanh": tf.tanh, "relu": tf.nn.relu, "elu": tf.nn.elu, "sigmoid": tf.sigmoid, "identity": tf.identity,
}


class DenseLayer(NamedTuple):
    """What a per-example gradient needs from one layer: ``preactivation = inputs @ kernel + bias``."""

    inputs: tf.Tensor
    """[rows, in_dim]."""
    preactivation: tf.Tensor
    """[rows, units]."""
    kernel: tf.Variable
    bias: tf.Variable


def dense(x: tf.Tensor, units: int, name: str, activation=None, kernel_scale: float = 1.0,
          layers: list | None = None) -> tf.Tensor:
    """``activation(x @ kernel + bias)`` with variables ``<scope>/<name>/kernel`` and ``.../bias``.

    ``layers``, when given, receives this layer's :class:`DenseLayer`.
    """
    with tf1.variable_scope(name):
        in_dim = int(x.shape[-1])
        kernel = tf1.get_variable("kernel", [in_dim, units], tf.float32,
                                  initializer=tf1.glorot_uniform_initializer() if kernel_scale == 1.0
                                  else tf1.orthogonal_initializer(kernel_scale))
        bias = tf1.get_variable("bias", [units], tf.float32, initializer=tf1.zeros_initializer())
        out = tf.matmul(x, kernel) + bias
        if layers is not None:
            layers.append(DenseLayer(x, out, kernel, bias))
        return activation(out) if activation is not None else out


def mlp(x: tf.Tensor, hidden_sizes: Sequence[int], activation: str, out_dim: int,
        out_scale: float = 1.0, layers: list | None = None) -> tf.Tensor:
    """Hidden layers ``dense_0 ... dense_k`` with the named activation, then a linear ``out`` layer.

    ``layers``, when given, receives each layer's :class:`DenseLayer` in order.
    """
    fn = ACTIVATION_FNS[activation]
    for i, units in enumerate(hidden_sizes):
        x = dense(x, units, f"dense_{i}", activation=fn, layers=layers)
    return dense(x, out_dim, "out", kernel_scale=out_scale, layers=layers)
