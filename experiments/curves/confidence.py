"""The 95% Student-t interval of a mean over seeds, in closed form (no SciPy): the band and the +- of
``experiments.plot``."""
from __future__ import annotations

import math

import numpy as np

CONFIDENCE = 0.95


def t_two_sided_probability(t: float, df: int) -> float:
    """P(|T| < t) for Student's t with an integer ``df`` >= 1, by the closed-form finite series."""
    theta = math.atan(t / math.sqrt(df))
    c, s = math.cos(theta), math.sin(theta)
    if df % 2 == 1:
        total, term = 0.0, c
        for k in range(1, (df - 1) // 2 + 1):  # cos + (2/3) cos^3 + (2*4)/(3*5) cos^5 ...
            total += term
            term *= c * c * (2 * k) / (2 * k + 1)
        return 2.0 / math.pi * (theta + s * total)
    total, term = 0.0, 1.0
    for k in range(1, df // 2 + 1):  # 1 + (1/2) cos^2 + (1*3)/(2*4) cos^4 ...
        total += term
        term *= c * c * (2 * k - 1) / (2 * k)
    return s * total


def t_quantile(df: int, confidence: float = CONFIDENCE) -> float:
    """The t such that P(|T| < t) = ``confidence`` (e.g. 12.706 for df 1, 2.262 for df 9), by bisection."""
    low, high = 0.0, 1.0
    while t_two_sided_probability(high, df) < confidence:
        high *= 2.0
    for _ in range(100):
        mid = (low + high) / 2.0
        if t_two_sided_probability(mid, df) < confidence:
            low = mid
        else:
            high = mid
    return (low + high) / 2.0


def mean_and_ci(values: np.ndarray, confidence: float = CONFIDENCE):
    """Column-wise over rows (seeds), ignoring NaN: (mean, t half-width, count). Half-width is NaN if count < 2."""
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    present = np.isfinite(values)
    count = present.sum(axis=0)
    safe = np.where(present, values, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, safe.sum(axis=0) / np.maximum(count, 1), np.nan)
        squares = np.where(present, (values - mean) ** 2, 0.0).sum(axis=0)
        std = np.sqrt(squares / (count - 1))
        t = np.array([t_quantile(int(n) - 1, confidence) if n >= 2 else np.nan for n in count])
        half = np.where(count >= 2, t * std / np.sqrt(count), np.nan)
    return mean, half, count
