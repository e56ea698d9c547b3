"""The interface every baseline implements, and what its graph part is given.

A baseline lowers the variance of the policy-gradient estimate without biasing it: E[grad log pi(tau) b] = 0
for any b that does not depend on the action taken. Most baselines act on the per-step weights (the
reward-to-go or the return minus b); the essay's optimal baseline acts per parameter component, on the
gradient itself. So the interface has a hook for each place a baseline can act, all of them optional:

=====================  ========================================================================================
hook                   when, and what it does
=====================  ========================================================================================
``policy_gradients``   graph build, after the loss and before the optimizer: return one tensor per policy
                       variable to replace d loss / d variable (the optimal baseline), or None.
``build``              graph build, after the optimizer: the baseline's own graph part (the value net).
``graph_metrics``      {Metric: tensor} fetched with every update (progress row, console, TensorBoard).
``histograms``         {tag: tensor} added to the histogram summaries.
``fed_metrics``        Metrics computed in Python (``batch_metrics``); TensorBoard gets a placeholder each.
``start``              once the session exists and the variables are initialised: keep the session.
``weights``            every epoch: ``weights(raw, batch)`` -> the [N, T] raw weights minus b (numpy).
``batch_metrics``      every epoch, after ``weights``: {Metric: float} for ``fed_metrics``.
``feed``               every update: extra {placeholder: value} the update's fetches need; the placeholders
                       are listed once by ``feed_placeholders``.
``after_update``       every epoch, after the policy's step (the value net's fit).
=====================  ========================================================================================

A factory ``factory(config) -> Baseline`` makes one per agent; ``--baseline package.module:factory`` loads
a user's factory the way ``--env package.module:Env-v0`` loads a user's env (see :mod:`blocs.baselines`).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:  # the annotations only: this module builds no graph
    from blocs.tf1 import tf




class PolicyGraph(NamedTuple):
    """The graph as built up to the loss: what a baseline's graph part may use."""

    inputs: object
    """:class:`blocs.placeholders.Inputs` (``obs``, ``act``, ``q_values``, ``mask``)."""
    observations: tf.Tensor
    """[N, T, obs_dim]: what the policy sees (normalised when ``normalize_obs``); a value net sees the same."""
    policy: object
    """The policy head (:class:`blocs.policy.CategoricalPolicy` or :class:`blocs.policy.GaussianPolicy`)."""
    rows: tf.Tensor | None
    """[M, 2] (n, t) rows that ``policy.layers`` ran on (:mod:`blocs.fast_paths`); None: all N*T rows."""
    loss: object
    """:class:`blocs.loss.LossTerms`."""


class Baseline:
    """No baseline: the weights go to the loss unchanged. Subclass it and override the hooks you need."""

    name = "none"
    leave_one_out = False
    """True when the baseline supports ``baseline_leave_one_out`` (b of trajectory i from the others)."""
    acts_on_gradient = False
    """True when it acts on the gradient (``policy_gradients``): the weights must then not be normalised."""
    fed_metrics: tuple = ()

    def policy_gradients(self, graph: PolicyGraph) -> list | None:
        return None

    def build(self, graph: PolicyGraph) -> None:
        pass

    def graph_metrics(self) -> dict:
        return {}

    def histograms(self) -> dict:
        return {}

    def start(self, session) -> None:
        pass

    def weights(self, raw: np.ndarray, batch) -> np.ndarray:
        return raw

    def batch_metrics(self, raw: np.ndarray, weights: np.ndarray, batch) -> dict:
        return {}

    def feed_placeholders(self) -> tuple:
        return ()

    def feed(self, batch) -> dict:
        return {}

    def after_update(self, batch) -> None:
        pass


def masked_mean(values: np.ndarray, mask: np.ndarray) -> float:
    steps = float(np.sum(mask))
    return float(np.sum(values * mask) / steps) if steps else 0.0
