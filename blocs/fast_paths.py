"""Speed, kept apart from the math: three ways of computing the same numbers faster, applied by the graph builder.

The blocs a learner reads (:mod:`blocs.policy`, :mod:`blocs.networks`, :mod:`blocs.loss`) show the plain
computation. With ``Config.fast_paths`` on (the default), :func:`agents.graph.build_graph` builds the policy
through this module instead; the loss and its gradient are the same up to float rounding (a test holds the
two side by side).

1. **Real steps only.** A padded batch [N, T] is mostly padding early in training. The policy is applied a
   second time, with the same variables, in ``policy/real_steps``, to the M rows the mask marks as real
   (gathered, then log pi and the entropy scattered back to [N, T] with zeros on the padding), so the update
   costs what its real steps cost. ``policy/logits`` (or ``policy/mean``) stays the all-rows application
   that acting uses.
2. **Narrowing layers' gradient.** For ``x @ kernel`` with fewer units than inputs (the output layer), the
   kernel's gradient x^T dy is [in_dim, units] with units small; TF's CPU matmul computes that shape about
   3x slower than its transpose dy^T x (measured with 6700 rows of CartPole's [64, 2] output layer). The
   gradient registered here forms (dy^T x)^T instead: the same sums in another order. Every other matmul
   gets TF's own gradient, op for op.
3. **Lean acting.** ``sample_action/action`` runs on the [N, T, D] observations placeholder the update is fed
   (the agent feeds [n, 1, D]), with the reshapes of the padded layout around the MLP. ``sample_action/lean``
   applies the same variables to an [n, D] placeholder of the env's own observation dtype (a float64 env's
   observations are cast in the graph, not in numpy) and samples from the [n, num_actions] logits directly:
   the ops acting needs and no others. Row for row it is the same computation as ``sample_action/action``
   (same shapes into every matmul, the same stateless seed), so it draws the same actions.
"""
from __future__ import annotations

import contextlib
from typing import NamedTuple, Sequence

import numpy as np

from blocs import policy as plain
from blocs.networks import ACTIVATION_FNS, mlp
from blocs.normalizer import ObsNormalizer, normalize
from blocs.tf1 import tf, tf1

NARROWING_MATMUL_GRADIENT = "NarrowingMatMul"
"""The name the gradient is registered under: fixed, so two graphs built from one config are identical."""


def _matmul_gradient(op, dy):
    x, kernel = op.inputs
    in_dim, units = kernel.shape.as_list()
    if op.get_attr("transpose_a") or op.get_attr("transpose_b") or units is None or units >= in_dim:
        # TF's own MatMul gradient for the untransposed case (the ops it builds, with the same attributes).
        return (tf.raw_ops.MatMul(a=dy, b=kernel, transpose_b=True, grad_a=True),
                tf.raw_ops.MatMul(a=x, b=dy, transpose_a=True, grad_b=True))
    return tf.matmul(dy, kernel, transpose_b=True), tf.transpose(tf.matmul(dy, x, transpose_a=True))


tf.RegisterGradient(NARROWING_MATMUL_GRADIENT)(_matmul_gradient)


@contextlib.contextmanager
def narrowing_matmul_gradient(enabled: bool = True):
    """Inside this block, the matmuls created get the gradient above (a no-op block when not ``enabled``)."""
    if not enabled:
        yield
        return
    with tf1.get_default_graph().gradient_override_map({"MatMul": NARROWING_MATMUL_GRADIENT}):
        yield


class RealStepsPolicy(NamedTuple):
    """A policy whose ``logp``, ``entropy`` and ``layers`` were computed on the real steps only."""

    policy: plain.CategoricalPolicy | plain.GaussianPolicy
    """As the plain head returns it; ``logp`` and ``entropy`` are [N, T] with zeros on the padding."""
    rows: tf.Tensor
    """[M, 2] int64 (n, t) of the real steps, row-major: the rows of ``policy.layers`` (whose last
    pre-activation is the [M, num_actions] logits or [M, act_dim] mean that ``logp`` was computed from)."""


def _real_steps(obs: tf.Tensor, act: tf.Tensor, mask: tf.Tensor) -> tuple:
    """The (n, t) index of every real step, row-major, and the observations and actions at them."""
    rows = tf.where(mask > 0, name="rows")
    return rows, tf.gather_nd(obs, rows, name="real_obs"), tf.gather_nd(act, rows, name="real_act")


def _scatter(values: tf.Tensor, rows: tf.Tensor, mask: tf.Tensor, name: str) -> tf.Tensor:
    """[M] values at ``rows`` as a tensor shaped like ``mask``, zeros on the padding."""
    return tf.scatter_nd(rows, values, tf.shape(mask, out_type=tf.int64), name=name)


def categorical_policy(obs: tf.Tensor, act: tf.Tensor, mask: tf.Tensor, num_actions: int,
                       hidden_sizes: Sequence[int], activation: str, check_numerics: bool = False) -> RealStepsPolicy:
    """:func:`blocs.policy.categorical_policy`, its learning tensors computed on the real steps only."""
    with tf1.variable_scope("policy") as scope:
        logits = plain.policy_network(obs, hidden_sizes, activation, num_actions, "logits", check_numerics)
        scope.reuse_variables()
        with tf1.name_scope("real_steps"):
            rows, real_obs, real_act = _real_steps(obs, act, mask)
            layers: list = []
            real_logits = mlp(real_obs, hidden_sizes, activation, num_actions, out_scale=plain.OUT_SCALE,
                              layers=layers)
            if check_numerics:
                real_logits = plain.checked(real_logits, "policy/logits")
        log_probs = tf.nn.log_softmax(real_logits, name="log_probs")
        logp = _scatter(plain.categorical_logp(log_probs, real_act), rows, mask, "logp")
        entropy = _scatter(plain.categorical_entropy(log_probs), rows, mask, "entropy")
        variables = plain.trainable_variables(scope)
    return RealStepsPolicy(plain.CategoricalPolicy(logits, logp, entropy, variables, tuple(layers)), rows)


def gaussian_policy(obs: tf.Tensor, act: tf.Tensor, mask: tf.Tensor, act_dim: int, hidden_sizes: Sequence[int],
                    activation: str, log_std_init: float, check_numerics: bool = False) -> RealStepsPolicy:
    """:func:`blocs.policy.gaussian_policy`, its log-probabilities computed on the real steps only."""
    with tf1.variable_scope("policy") as scope:
        mean = plain.policy_network(obs, hidden_sizes, activation, act_dim, "mean", check_numerics)
        log_std = plain.log_std_variable(act_dim, log_std_init)
        scope.reuse_variables()
        with tf1.name_scope("real_steps"):
            rows, real_obs, real_act = _real_steps(obs, act, mask)
            layers: list = []
            real_mean = mlp(real_obs, hidden_sizes, activation, act_dim, out_scale=plain.OUT_SCALE, layers=layers)
            if check_numerics:
                real_mean = plain.checked(real_mean, "policy/mean")
        logp = _scatter(plain.gaussian_logp(real_act, real_mean, log_std), rows, mask, "logp")
        entropy = plain.gaussian_entropy(log_std, tf.shape(obs)[:2])
        variables = plain.trainable_variables(scope)
    return RealStepsPolicy(plain.GaussianPolicy(mean, log_std, logp, entropy, variables, tuple(layers)), rows)


class LeanActing(NamedTuple):
    """``sample_action/lean``: the acting subgraph on [n, D] observations."""

    obs: tf.Tensor
    """[n, obs_dim] placeholder, of the env's observation dtype (float32, or float64)."""
    sampled: tf.Tensor
    """[n, 1] int32 (Discrete) or [n, act_dim] float32 (Box): the actions ``sample_action/action`` draws."""


def lean_acting(policy: plain.CategoricalPolicy | plain.GaussianPolicy, normalizer: ObsNormalizer | None,
                obs_dtype: np.dtype, activation: str, seed: tf.Tensor, check_numerics: bool) -> LeanActing:
    """The acting subgraph: (normaliser,) the policy's MLP on its variables, (check,) stateless sampling.

    Built after everything else, so no op created before it (the initialisers' seeds) moves.
    """
    with tf1.name_scope("sample_action/lean/"):
        dtype = tf.float64 if np.dtype(obs_dtype) == np.float64 else tf.float32
        obs = tf1.placeholder(dtype, [None, policy.layers[0].kernel.shape[0]], name="obs")
        x = tf.cast(obs, tf.float32) if dtype != tf.float32 else obs
        if normalizer is not None:
            x = normalize(x, normalizer.mean, normalizer.var, name="normalized")
        out = _apply_layers(x, policy.layers, activation)
        if isinstance(policy, plain.CategoricalPolicy):
            logits = plain.checked(out, "policy/logits") if check_numerics else out
            sampled = tf.random.stateless_categorical(logits, 1, seed=seed, dtype=tf.int32, name="action")
        else:
            mean = plain.checked(out, "policy/mean") if check_numerics else out
            noise = tf.random.stateless_normal(tf.shape(mean), seed=seed, dtype=tf.float32)
            sampled = tf.add(mean, tf.exp(policy.log_std) * noise, name="action")
    return LeanActing(obs, sampled)


def _apply_layers(x: tf.Tensor, layers: Sequence, activation: str) -> tf.Tensor:
    """``x`` through the policy's dense layers (their variables, the ops :func:`blocs.networks.dense` makes)."""
    fn = ACTIVATION_FNS[activation]
    for i, layer in enumerate(layers):
        x = tf.matmul(x, layer.kernel) + layer.bias
        if i < len(layers) - 1:
            x = fn(x)
    return x
