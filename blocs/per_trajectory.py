"""Per-trajectory policy gradients in one backward pass, through the pre-activations of each dense layer.

For a layer ``z = x @ W + b`` evaluated on the rows (n, t) of a batch, the gradient of log pi(a_t|s_t) with
respect to W is the outer product x_nt^T delta_nt, where delta_nt = d log pi(a_t|s_t) / d z_nt. Rows do not
interact in the network, so one ``tf.gradients`` of sum(mask * logp) with respect to every layer's z gives
every delta at once. Then, per trajectory n:

    g_n(W) = sum_t x_nt^T delta_nt             g_n(b) = sum_t delta_nt           (the score of tau_n)
    G_n(W) = sum_t w_nt x_nt^T delta_nt        G_n(b) = sum_t w_nt delta_nt      (its weighted gradient)

Cost: the backward pass to the pre-activations is the one the ordinary gradient makes anyway; the
per-trajectory products then take N T sum_l in_l units_l multiply-adds for g and as many for G, twice the
final step x^T delta of the ordinary gradient (which sums over all N T rows at once). Memory grows from P
numbers (one gradient) to 2 N P (two per trajectory), N trajectories times P policy parameters: about
2 x 240 x 450 floats for CartPole with a (64,) policy at the start of training. Nothing is looped in Python
and no per-trajectory graph is built.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

from blocs.networks import DenseLayer
from blocs.tf1 import tf, tf1


class PerTrajectoryGradients(NamedTuple):
    score: tf.Tensor
    """[N, P] float32: g_n = grad_theta log pi(tau_n) = sum_t grad log pi(a_t|s_t)."""
    weighted: tf.Tensor
    """[N, P] float32: G_n = sum_t w_nt grad log pi(a_t|s_t); the batch gradient estimate is (1/N) sum_n G_n."""
    variables: list
    """The policy variables, in the order their components are laid out along P."""


def per_trajectory_gradients(layers: Sequence[DenseLayer], logp: tf.Tensor, mask: tf.Tensor,
                             weights: tf.Tensor, variables: Sequence[tf.Variable],
                             rows: tf.Tensor | None = None) -> PerTrajectoryGradients:
    """Score and weighted gradient of every trajectory, flattened along the variables, in scope ``per_trajectory``.

    ``logp``, ``mask`` and ``weights`` are [N, T]. Each layer's rows are the N*T steps in row-major order, or,
    with ``rows`` ([M, 2] int64 (n, t) indices, as :class:`blocs.policy.CategoricalPolicy` gives them), the M
    steps listed there; they are scattered into [N, T] (zeros elsewhere) before the per-trajectory sums.
    ``variables`` must be exactly the layers' kernels and biases (each used by one layer only).
    """
    with tf1.name_scope("per_trajectory"):
        shape = tf.shape(mask)
        deltas = tf.gradients(tf.reduce_sum(mask * logp), [layer.preactivation for layer in layers],
                              name="deltas")
        weight = weights[..., None]
        pieces = {}
        for i, (layer, delta) in enumerate(zip(layers, deltas)):
            in_dim, units = int(layer.inputs.shape[-1]), int(layer.preactivation.shape[-1])
            x = _padded(layer.inputs, in_dim, shape, rows, f"inputs_{i}")
            d = _padded(delta, units, shape, rows, f"delta_{i}")
            wd = d * weight
            pieces[layer.kernel.name] = (tf.einsum("ntd,ntu->ndu", x, d), tf.einsum("ntd,ntu->ndu", x, wd))
            pieces[layer.bias.name] = (tf.reduce_sum(d, axis=1), tf.reduce_sum(wd, axis=1))
        names = [v.name for v in variables]
        assert sorted(names) == sorted(pieces), f"variables {names} are not the layers' {sorted(pieces)}"
        n = shape[0]
        score = tf.concat([tf.reshape(pieces[name][0], [n, -1]) for name in names], axis=1, name="score")
        weighted = tf.concat([tf.reshape(pieces[name][1], [n, -1]) for name in names], axis=1, name="weighted")
    return PerTrajectoryGradients(score=score, weighted=weighted, variables=list(variables))


def _padded(values: tf.Tensor, dim: int, shape: tf.Tensor, rows: tf.Tensor | None, name: str) -> tf.Tensor:
    """[rows, dim] layer values as [N, T, dim]: reshaped when they cover every step, else scattered."""
    padded_shape = tf.concat([shape, [dim]], axis=0)
    if rows is None:
        return tf.reshape(values, padded_shape, name=name)
    return tf.scatter_nd(rows, values, tf.cast(padded_shape, tf.int64), name=name)


def unflatten(vector: tf.Tensor, variables: Sequence[tf.Variable]) -> list:
    """Split a [P] vector laid out like :class:`PerTrajectoryGradients` into tensors shaped like ``variables``."""
    sizes = [int(v.shape.num_elements()) for v in variables]
    parts = tf.split(vector, sizes)
    return [tf.reshape(part, v.shape) for part, v in zip(parts, variables)]


def num_parameters(variables: Sequence[tf.Variable]) -> int:
    return sum(int(v.shape.num_elements()) for v in variables)
