"""A plain REINFORCE with reward-to-go, written to be read next to the essay's Algorithm 2.

It does not use the blocs it is compared with: every part is written here again, as plainly as possible.
The loop in :func:`~agents.reference.harness.train` is assembled from seven named parts
(:data:`~agents.reference.names.PART_NAMES`), each behind a signature listed in :mod:`agents.reference.parts`
with its reference version. ``experiments.bisect`` swaps parts for the project's own
(:mod:`agents.reference.project_parts`), for a user's (``--part NAME=module:factory``) or for a known-broken
one (:mod:`agents.reference.injected_bugs`), and re-runs the essay's integration test after each swap.

The pass criterion is the essay's integration test made robust (:class:`blocs.criterion.Criterion`): the
moving average of the batch mean return over a window of epochs (5 in the presets' targets) reaches the goal
(195 on CartPole-v0) within the epoch budget. The returns it is measured on are counted by the harness on
the environment itself (:class:`~agents.reference.harness.EpisodeReturns`), not by any part, so a broken
collector or batching cannot fool it. Training stops as soon as the criterion holds.

This package holds everything only the bisect uses. Its ``__init__`` imports nothing, so that what needs no
TensorFlow loads without it: :mod:`agents.reference.names` (read by ``--help`` and the flag errors),
:mod:`~agents.reference.settings` (the settings the flags are checked into) and
:mod:`~agents.reference.numpy_parts` (the numpy parts, and the checks an exercise of one of them runs). Import
:mod:`~agents.reference.harness` or :mod:`~agents.reference.parts` for the rest.
"""
