"""Dense layers from ``get_variable`` + ``matmul`` (``tf.compat.v1.layers`` is gone with Keras 3)."""
from __future__ import annotations

from typing import NamedTuple, Sequence

from blocs.errors import UsageError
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


MAX_PARAMETERS = 50_000_000
"""The most weights a network of the agent may have: 200 MB of float32, about 600 MB with Adam's two slots.
Checked from the sizes before anything is built, so ``--hidden 100000,100000`` is refused in one line instead of
failing inside TensorFlow (or allocating gigabytes)."""


def parameter_count(in_dim: int, hidden_sizes: Sequence[int], out_dim: int) -> int:
    """Weights and biases of :func:`mlp` from ``in_dim`` through ``hidden_sizes`` to ``out_dim``."""
    sizes = [in_dim, *hidden_sizes, out_dim]
    return sum(a * b + b for a, b in zip(sizes, sizes[1:]))


def check_size(flag: str, in_dim: int, hidden_sizes: Sequence[int], out_dim: int) -> None:
    """UsageError when the network would have more than :data:`MAX_PARAMETERS` parameters."""
    count = parameter_count(in_dim, hidden_sizes, out_dim)
    if count > MAX_PARAMETERS:
        raise UsageError(f"{flag} {','.join(map(str, hidden_sizes))}: the network would have {count:,} parameters, "
                         f"more than the {MAX_PARAMETERS:,} it may have (4 bytes each, three times over with "
                         f"Adam's slots); use smaller layers")
