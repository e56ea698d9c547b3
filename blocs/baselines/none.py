"""``none``: the essay's plain estimators, the weights unchanged."""
from blocs.baselines.base import Baseline


def make(config) -> Baseline:
    return Baseline()
