"""The lab's statistics, numpy only: per estimator the variance against ``full`` (with a paired bootstrap),
the bias against an unbiased reference (paired differences, z-scores, a Bonferroni p-value), and the rows."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from experiments.variance_lab.estimators import REFERENCE, Estimator, is_unbiased

BOOTSTRAP = 300
"""Bootstrap resamples of the M batches for the variance ratio's error bars."""
Z_MOVED = 3.0
"""|z| beyond which the shift along the mean gradient counts as a moved mean (two-sided p ~ 0.003)."""
P_MOVED = 0.003
"""Bonferroni-corrected p-value of the largest per-component |z| below which the mean counts as moved."""


def _normal_two_sided_p(z: float) -> float:
    return math.erfc(abs(z) / math.sqrt(2.0))


def variance_statistics(samples: dict, reference: str = REFERENCE, bootstrap: int = BOOTSTRAP,
                        seed: int = 0) -> dict:
    """Per estimator, from ``samples[name]`` = [M, P] gradient vectors on the same M batches (row m = batch m):
    the mean norm, the norm of the mean, the total variance (trace of the covariance over the batches), its
    ratio to the reference's with a paired bootstrap (the same resampled batches for both) standard error and
    95% interval, and the cosine between the mean gradient and the reference's."""
    ref = np.asarray(samples[reference], np.float64)
    m = ref.shape[0]
    resamples = np.random.default_rng(seed).integers(0, m, size=(bootstrap, m))
    ref_var = ref.var(axis=0, ddof=1).sum()
    ref_boot = np.array([ref[idx].var(axis=0, ddof=1).sum() for idx in resamples])
    ref_mean = ref.mean(axis=0)
    out = {}
    for name, x in samples.items():
        x = np.asarray(x, np.float64)
        mean = x.mean(axis=0)
        total_var = x.var(axis=0, ddof=1).sum()
        boot = np.array([x[idx].var(axis=0, ddof=1).sum() for idx in resamples]) / ref_boot
        norms = np.linalg.norm(mean) * np.linalg.norm(ref_mean)
        out[name] = {
            "batches": m, "parameters": int(x.shape[1]),
            "mean_norm": float(np.linalg.norm(x, axis=1).mean()), "norm_of_mean": float(np.linalg.norm(mean)),
            "total_variance": float(total_var), "variance_ratio": float(total_var / ref_var),
            "variance_ratio_se": float(boot.std(ddof=1)),
            "variance_ratio_low": float(np.percentile(boot, 2.5)),
            "variance_ratio_high": float(np.percentile(boot, 97.5)),
            "cosine": float(mean @ ref_mean / norms) if norms > 0 else float("nan"),
        }
    return out


BIAS_KEYS = ("shift", "shift_se", "z_along", "max_abs_z", "p_bonferroni", "fraction_abs_z_over_1.96", "moved")


def bias_statistics(samples: dict, reference: str) -> dict:
    """Did each estimator's mean move away from an unbiased ``reference``'s? Paired differences
    d_m = x_m - reference_m over the same M batches, whose mean is the estimator's bias:

    - per component, z = mean(d) / se(d); ``max_abs_z`` with its Bonferroni-corrected p-value (valid whatever
      the correlation between components; normal approximation), and the fraction of |z| > 1.96 (about 0.05
      when nothing moved);
    - ``shift``: the mean of d projected on the direction u of the reference's mean gradient, as a fraction
      of the reference's mean along u (an O(1/N) shrink of the gradient shows here as about -1/N), with its
      standard error and z-score ``z_along``. u is estimated from the even batches and the test uses the odd
      ones, so u does not depend on the differences it tests;
    - ``moved``: |z_along| > Z_MOVED or the Bonferroni p < P_MOVED.
    The reference itself (d = 0) gets NaN statistics and moved = False.
    """
    ref = np.asarray(samples[reference], np.float64)
    m = ref.shape[0]
    u = ref[0::2].mean(axis=0)
    u = u / np.linalg.norm(u) if np.linalg.norm(u) > 0 else u
    ref_along = (ref[1::2] @ u).mean()
    out = {}
    for name, x in samples.items():
        d = np.asarray(x, np.float64) - ref
        d_mean, d_se = d.mean(axis=0), d.std(axis=0, ddof=1) / math.sqrt(m)
        live = d_se > 0
        z = d_mean[live] / d_se[live]
        s = d[1::2] @ u
        s_se = s.std(ddof=1) / math.sqrt(len(s)) if len(s) > 1 else 0.0
        if not z.size or s_se == 0 or ref_along == 0:
            out[name] = {key: float("nan") for key in BIAS_KEYS} | {"moved": False}
            continue
        max_abs_z = float(np.abs(z).max())
        p_bonferroni = min(1.0, z.size * _normal_two_sided_p(max_abs_z))
        z_along = float(s.mean() / s_se)
        out[name] = {"shift": float(s.mean() / ref_along), "shift_se": float(s_se / abs(ref_along)),
                     "z_along": z_along, "max_abs_z": max_abs_z, "p_bonferroni": p_bonferroni,
                     "fraction_abs_z_over_1.96": float(np.mean(np.abs(z) > 1.96)),
                     "moved": bool(abs(z_along) > Z_MOVED or p_bonferroni < P_MOVED)}
    return out


def lab_rows(samples: dict, estimators: Sequence[Estimator], seed: int = 0) -> tuple[str, list[dict]]:
    """The unbiased reference (the exactly unbiased estimator of lowest total variance) and one row per
    estimator: variance statistics against ``full``, bias statistics against ``full`` (``*_vs_full``) and
    against the unbiased reference (``*_vs_ref``), which is far more sensitive when it has low variance."""
    variance = variance_statistics(samples, seed=seed)
    unbiased = min((e.name for e in estimators if is_unbiased(e)), key=lambda n: variance[n]["total_variance"])
    vs_full, vs_ref = bias_statistics(samples, REFERENCE), bias_statistics(samples, unbiased)
    rows = []
    for e in estimators:
        row = {"estimator": e.name, "unbiased": is_unbiased(e), "bias_reference": unbiased, **variance[e.name]}
        row.update({f"{key}_vs_full": value for key, value in vs_full[e.name].items()})
        row.update({f"{key}_vs_ref": value for key, value in vs_ref[e.name].items()})
        rows.append(row)
    return unbiased, rows

