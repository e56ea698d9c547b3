"""The lab's estimators: ``full`` or ``rtg`` weights, optionally with a baseline (``+mean``, ``+optimal-loo``,
``+value``, a plug-in ``+package.module:factory``), parsed from ``--estimators``."""
from __future__ import annotations

from typing import NamedTuple

from blocs.errors import UsageError

REFERENCE = "full"
WEIGHTS = {"full": False, "rtg": True}
"""Estimator prefix -> reward_to_go."""
BASELINE_NAMES = ("mean", "mean-loo", "optimal", "optimal-loo", "value")
"""The lab's own estimators; any other baseline (a ``package.module:factory`` or a registered one) that acts
on the weights is measured through its :class:`blocs.baselines.Baseline` interface."""
LAB_BASELINES = ("none", "mean", "optimal", "value")
DEFAULT_ESTIMATORS = ("full,rtg,full+mean,full+mean-loo,rtg+mean,full+optimal,full+optimal-loo,rtg+optimal,"
                      "rtg+value")


class Estimator(NamedTuple):
    name: str
    reward_to_go: bool
    baseline: str
    """none, mean, optimal, value, or the name of a plug-in baseline."""
    leave_one_out: bool


def is_plug_in(baseline: str) -> bool:
    """A baseline the lab reaches through the plug-in interface: a user's, or a registered one of its own."""
    from blocs.baselines.registry import REGISTRY, is_reference

    return is_reference(baseline) or (baseline in REGISTRY and baseline not in LAB_BASELINES)


def parse_estimators(text: str) -> list[Estimator]:
    """``"full,rtg+value"`` -> estimators; ``full`` (the reference) is always first, whether listed or not."""
    names = [part.strip() for part in text.split(",") if part.strip()]
    if not names:
        raise UsageError("--estimators is empty; list some, e.g. full,rtg,rtg+mean")
    out = []
    for name in [REFERENCE] + [n for n in names if n != REFERENCE]:
        weights, plus, baseline = name.partition("+")
        unknown_baseline = baseline and baseline not in BASELINE_NAMES and not is_plug_in(baseline)
        if weights not in WEIGHTS or (plus and not baseline) or unknown_baseline:
            raise UsageError(f"unknown estimator {name!r}; use full or rtg, optionally followed by "
                             f"+{', +'.join(BASELINE_NAMES)} or +package.module:factory (e.g. rtg+value)")
        if any(e.name == name for e in out):
            continue
        if is_plug_in(baseline):
            out.append(Estimator(name, WEIGHTS[weights], baseline, False))
            continue
        base, _, loo = (baseline or "none").partition("-")
        out.append(Estimator(name, WEIGHTS[weights], base, loo == "loo"))
    return out



def is_unbiased(estimator: Estimator) -> bool:
    """Exactly unbiased: no baseline, a leave-one-out one, or V fitted only on earlier batches (a plug-in
    baseline is not known to be)."""
    return estimator.baseline in ("none", "value") or estimator.leave_one_out

