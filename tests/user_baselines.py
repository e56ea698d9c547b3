"""A baseline written outside the project, loaded with ``--baseline tests.user_baselines:median``."""
import numpy as np

from blocs.baselines import Baseline
from blocs.metrics import BASELINE_VALUE, Metric

ABOVE_MEDIAN = Metric("above_median", "baseline/above_median", "share of real steps whose weight exceeds b")


class Median(Baseline):
    """Subtract the median of the raw weights over the batch's real steps."""

    name = "median"
    fed_metrics = (BASELINE_VALUE, ABOVE_MEDIAN)

    def weights(self, raw, batch):
        return raw - np.median(raw[batch.mask > 0]) * batch.mask

    def batch_metrics(self, raw, weights, batch):
        real = batch.mask > 0
        return {BASELINE_VALUE: float(np.median(raw[real])), ABOVE_MEDIAN: float(np.mean(weights[real] > 0))}


def median(config):
    return Median()


def not_a_baseline(config):
    return "median"
