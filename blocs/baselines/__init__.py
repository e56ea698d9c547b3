"""Baselines as plug-ins: one interface (:class:`blocs.baselines.base.Baseline`), one file per baseline.

``make_baseline(config)`` builds the baseline ``config.baseline`` names: a built-in one from
:data:`blocs.baselines.registry.REGISTRY` (``none``, ``mean``, ``optimal``, ``value``), or a user's, written as
``package.module:factory``, whose module is imported and whose ``factory(config)`` is called.
"""
from __future__ import annotations

import numpy as np

from blocs.baselines.base import Baseline, PolicyGraph, masked_mean
from blocs.baselines.registry import REGISTRY, factory
from blocs.baselines.guard import GuardedBaseline
from blocs.errors import USER_ERRORS, UsageError, user_failure

NORMALIZE_EPS = 1e-8
"""Added to the std when normalising advantages, so a batch of equal weights does not divide by zero."""


def make_baseline(config) -> Baseline:
    """The baseline ``config.baseline`` names, checked against the config's other baseline fields."""
    made = factory(config.baseline)
    who = f"baseline {config.baseline!r}"
    try:
        baseline = made(config)
    except USER_ERRORS as exc:  # noqa: BLE001 - the user's factory failed: named, in one line
        if config.baseline in REGISTRY:
            raise
        raise user_failure(who, "factory(config)", exc) from None
    if not isinstance(baseline, Baseline):
        raise UsageError(f"{who}: its factory returned {type(baseline).__name__}, not a blocs.baselines.Baseline")
    if config.baseline not in REGISTRY:
        baseline = GuardedBaseline(baseline, who)
    if config.baseline_leave_one_out and not baseline.leave_one_out:
        raise UsageError(f"baseline {config.baseline!r} has no leave-one-out variant: "
                         f"drop baseline_leave_one_out (--leave-one-out)")
    if config.normalize_advantages and baseline.acts_on_gradient:
        raise UsageError(f"baseline {config.baseline!r} acts per parameter component on the gradient, not on the "
                         f"per-step weights: drop normalize_advantages")
    return baseline


def normalize_advantages(weights: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(w - mean) / (std + eps) with mean and std over the real steps; padding stays 0."""
    real = np.asarray(mask) > 0
    values = weights[real]
    if values.size == 0:
        return weights
    out = (weights - values.mean()) / (values.std() + NORMALIZE_EPS)
    return (out * mask).astype(weights.dtype)


__all__ = ["Baseline", "PolicyGraph", "REGISTRY", "factory", "make_baseline", "masked_mean", "normalize_advantages"]
