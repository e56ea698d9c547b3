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
        out = _matmul(x, kernel, in_dim, units) + bias
        if layers is not None:
            layers.append(DenseLayer(x, out, kernel, bias))
        return activation(out) if activation is not None else out


NARROWING_MATMUL_GRADIENT = "NarrowingMatMul"
"""The gradient of ``x @ kernel`` for layers with fewer units than inputs, registered under this name.

The kernel's gradient x^T dy is [in_dim, units] with units small (2 for CartPole's output layer); TF's CPU
matmul computes that shape about 3x slower than its transpose dy^T x ([units, in_dim]), measured with 6700
rows. This gradient forms (dy^T x)^T instead: the same sums, in another order of evaluation.
"""


def _narrowing_matmul_gradient(op, dy):
    x, kernel = op.inputs
    return tf.matmul(dy, kernel, transpose_b=True), tf.transpose(tf.matmul(dy, x, transpose_a=True))


tf.RegisterGradient(NARROWING_MATMUL_GRADIENT)(_narrowing_matmul_gradient)


def _matmul(x: tf.Tensor, kernel: tf.Tensor, in_dim: int, units: int) -> tf.Tensor:
    """``x @ kernel``, with the faster gradient above when the layer narrows (a fixed name: graphs built
    twice from one config stay identical)."""
    if units >= in_dim:
        return tf.matmul(x, kernel)
    with tf1.get_default_graph().gradient_override_map({"MatMul": NARROWING_MATMUL_GRADIENT}):
        return tf.matmul(x, kernel)


def mlp(x: tf.Tensor, hidden_sizes: Sequence[int], activation: str, out_dim: int,
        out_scale: float = 1.0, layers: list | None = None) -> tf.Tensor:
    """Hidden layers ``dense_0 ... dense_k`` with the named activation, then a linear ``out`` layer.

    ``layers``, when given, receives each layer's :class:`DenseLayer` in order.
    """
    fn = ACTIVATION_FNS[activation]
    for i, units in enumerate(hidden_sizes):
        x = dense(x, units, f"dense_{i}", activation=fn, layers=layers)
    return dense(x, out_dim, "out", kernel_scale=out_scale, layers=layers)
