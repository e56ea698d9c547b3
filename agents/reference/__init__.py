"""A plain REINFORCE with reward-to-go, written to be read next to the essay's Algorithm 2.

It does not use the blocs it is compared with: every part is written here again, as plainly as possible.
The loop in :func:`~agents.reference.harness.train` is assembled from seven named parts
(:data:`~agents.reference_names.PART_NAMES`), each behind a signature listed in :mod:`agents.reference.parts`
with its reference version. ``experiments.bisect`` swaps parts for the project's own (``agents.project_parts``),
for a user's (``--part NAME=module:factory``) or for a known-broken one (``agents.injected_bugs``), and re-runs
the essay's integration test after each swap.

The pass criterion is the essay's integration test made robust (:class:`blocs.criterion.Criterion`): the
moving average of the batch mean return over a window of epochs (5 in the presets' targets) reaches the goal
(195 on CartPole-v0) within the epoch budget. The returns it is measured on are counted by the harness on
the environment itself (:class:`~agents.reference.harness.EpisodeReturns`), not by any part, so a broken
collector or batching cannot fool it. Training stops as soon as the criterion holds.
"""

from agents.reference.harness import ALGORITHM, EpisodeReturns, Parts, Result, Settings, build_graph, train
from agents.reference.parts import (Batch, Collector, PartError, Placeholders, Policy, Trajectory, as_trajectories,
                                    batching, blame, check_batch, check_placeholders, check_policy, loss, optimizer,
                                    placeholders, policy, returns)
from agents.reference_names import PART_NAMES, REFERENCE_FIELDS

__all__ = ["ALGORITHM", "PART_NAMES", "REFERENCE_FIELDS", "Batch", "Collector", "EpisodeReturns", "PartError",
           "Parts", "Placeholders", "Policy", "Result", "Settings", "Trajectory", "as_trajectories", "batching",
           "blame", "build_graph", "check_batch", "check_placeholders", "check_policy", "loss", "optimizer",
           "placeholders", "policy", "returns", "train"]
