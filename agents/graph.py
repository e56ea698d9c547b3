"""The REINFORCE graph, built in the order of the essay's algorithm: one function, one line per step.

The order of the steps is also the order in which ops are created, which is what the initialisers' seeds
come from under ``set_random_seed``: moving a step changes every number of a run (``tests/learning/test_golden.py``).
"""
from __future__ import annotations

from typing import NamedTuple

import gymnasium as gym

from blocs import fast_paths
from blocs.baselines import Baseline, PolicyGraph
from blocs.config import Config
from blocs.envs import is_discrete
from blocs.loss import LossTerms, pseudo_loss
from blocs.metrics import ENTROPY, GRAD_NORM, LOSS
from blocs.normalizer import ObsNormalizer, observation_normalizer
from blocs.optimizer import TrainOp, adam_train_op
from blocs.placeholders import Inputs, make_inputs
from blocs.policy import (Actions, CategoricalPolicy, GaussianPolicy, categorical_policy, gaussian_policy,
                          policy_actions)
from blocs.summaries import Summaries, build_summaries
from blocs.tf1 import tf


class ReinforceGraph(NamedTuple):
    """The tensors and ops of one agent's graph, by step."""

    inputs: Inputs
    """Scope ``inputs``: the placeholders ``obs``, ``act``, ``q_values``, ``mask``, ``sample_seed``."""
    normalizer: ObsNormalizer | None
    """Scope ``obs_normalizer`` (``normalize_obs``), else None."""
    observations: tf.Tensor
    """What the policy (and a value net) sees: the normalised observations, or ``inputs.obs``."""
    policy: CategoricalPolicy | GaussianPolicy
    """Scope ``policy``: the head, with log pi(a_t|s_t) and the entropy of the fed actions."""
    rows: tf.Tensor | None
    """The real-step rows the head's learning tensors ran on (:mod:`blocs.fast_paths`), None: all rows."""
    actions: Actions
    """Scope ``sample_action``: ``sampled`` and ``mode``."""
    loss: LossTerms
    """Scope ``loss``: the masked pseudo-loss."""
    optimizer: TrainOp
    """Scope ``optimizer``: Adam's step and the gradient norm."""
    baseline: Baseline
    """The baseline; its graph parts (scopes ``baseline``, ``value``) are built by its hooks."""
    metrics: dict
    """{Metric: tensor}: what the update fetches (loss, entropy, gradient norm, the baseline's)."""
    summaries: Summaries
    """Scope ``summaries``: the scalar and histogram summary ops."""
    lean_acting: fast_paths.LeanActing | None
    """``sample_action/lean`` (:mod:`blocs.fast_paths`, ``config.fast_paths``), else None."""


def build_graph(config: Config, observation_space: gym.Space, action_space: gym.Space, baseline: Baseline,
                check_numerics: bool) -> ReinforceGraph:
    """The essay's Algorithm 1/2 as a graph, in the default graph (the agent enters its own ``tf.Graph``)."""
    inputs = make_inputs(observation_space, action_space)
    normalizer = observation_normalizer(inputs.obs, inputs.mask) if config.normalize_obs else None
    observations = normalizer.normalized if normalizer else inputs.obs
    policy, rows = _policy(config, observations, inputs, action_space, check_numerics)
    actions = policy_actions(policy, inputs.sample_seed)
    loss = pseudo_loss(policy.logp, inputs.q_values, inputs.mask, policy.entropy, check_numerics,
                       config.entropy_coef)
    so_far = PolicyGraph(inputs, observations, policy, rows, loss)
    gradients = baseline.policy_gradients(so_far)  # the optimal baseline acts on the gradient: before Adam
    optimizer = adam_train_op(loss.total, policy.variables, config.lr, gradients, check_numerics)
    with fast_paths.narrowing_matmul_gradient(config.fast_paths):
        baseline.build(so_far)  # the value net, after the optimizer: it has its own fit op
    metrics = {LOSS: loss.pseudo_loss, ENTROPY: loss.entropy, GRAD_NORM: optimizer.grad_norm,
               **baseline.graph_metrics()}
    summaries = build_summaries(metrics, baseline.fed_metrics, policy.variables, inputs.act, inputs.q_values,
                                inputs.mask, baseline.histograms())
    lean = fast_paths.lean_acting(policy, normalizer, observation_space.dtype, config.activation, inputs.sample_seed,
                                  check_numerics) if config.fast_paths else None  # last: no earlier op moves
    return ReinforceGraph(inputs, normalizer, observations, policy, rows, actions, loss, optimizer, baseline,
                          metrics, summaries, lean)


def _policy(config: Config, observations: tf.Tensor, inputs: Inputs, action_space: gym.Space,
            check_numerics: bool) -> tuple:
    """The policy head for the action space and the rows its learning tensors ran on: plain (all rows, None),
    or through :mod:`blocs.fast_paths` (``config.fast_paths``)."""
    discrete = is_discrete(action_space)
    size = int(action_space.n) if discrete else int(action_space.shape[0])
    args = (config.hidden_sizes, config.activation) + (() if discrete else (config.log_std_init,))
    with fast_paths.narrowing_matmul_gradient(config.fast_paths):
        if not config.fast_paths:
            head = categorical_policy if discrete else gaussian_policy
            return head(observations, inputs.act, size, *args, check_numerics=check_numerics), None
        head = fast_paths.categorical_policy if discrete else fast_paths.gaussian_policy
        fast = head(observations, inputs.act, inputs.mask, size, *args, check_numerics=check_numerics)
        return fast.policy, fast.rows
