"""Every statistic of an epoch, named once: its progress-row key (the ``progress.csv`` column) and its tag.

The console table, ``progress.csv`` and TensorBoard all read the values recorded under these names, so a
statistic is computed in one place and shown everywhere under the same two names. To add one: a
:class:`Metric` here (or in your baseline's module), then record its value where it is computed - a graph
tensor in the graph builder's ``graph_metrics``, or a number from Python in :func:`batch_metrics` or a
baseline's ``batch_metrics``; a new built-in column goes into :data:`PROGRESS` with ``added=True``, so that
the runs written before it existed still resume (their ``progress.csv`` goes on without it).

:data:`PROGRESS_COLUMNS` is the one list of ``progress.csv``'s built-in columns, derived from
:data:`PROGRESS`; a baseline's metrics follow them.
"""
from __future__ import annotations

from typing import NamedTuple


class Metric(NamedTuple):
    key: str
    """Key in the progress row, the ``progress.csv`` column when it is one."""
    tag: str
    """TensorBoard scalar tag (``returns/``, ``loss/``, ``policy/``, ``time/``...)."""
    doc: str
    in_row: bool = True
    """False for a TensorBoard-only metric (the progress row has what it is computed from)."""
    added: bool = False
    """A column added after ``progress.csv`` files were first written: an older run's file lacks it, and that
    run resumes without it."""


class Counter(NamedTuple):
    """A column of the progress row that is no statistic of the batch: a count of the run, or a timing."""

    key: str
    doc: str
    added: bool = False
    """As :attr:`Metric.added`."""


# The run's counters and timings, written by the trainer into every progress row.
EPOCH = Counter("epoch", "the epoch, from 0")
ENV_STEPS = Counter("env_steps", "env steps of the run's batches so far, this epoch's included")
SECONDS = Counter("seconds", "training seconds so far (sampling, update, logging)")
BATCH_STEPS = Counter("batch_steps", "env steps of this epoch's batch (its real steps)")
VECTOR_STEPS = Counter("vector_steps", "steps of the vector env that collected the batch")
IDLE_STEPS = Counter("idle_steps", "sub-env steps that waited, their trajectory complete, for the batch to end")
TIME_SAMPLING = Counter("time_sampling", "seconds of collecting the batch")
TIME_WEIGHTS = Counter("time_weights", "seconds of computing the weights (reward-to-go, baseline)")
TIME_UPDATE = Counter("time_update", "seconds of the gradient step")
RETURN_LAST100 = Counter("return_last100", "mean return of the run's last 100 completed episodes (of all of "
                         "them while there are fewer)", added=True)
SOLVED_ENV_STEPS = Counter("solved_env_steps", "env steps at which that mean first reached the env's "
                           "reward_threshold, Gym's 'solved' (NaN until then, or if the env has none)", added=True)


# Computed in Python from the batch.
RETURN_MEAN = Metric("return_mean", "returns/average", "mean return r(tau) of the batch's trajectories")
RETURN_MAX = Metric("return_max", "returns/max", "largest return of the batch")
RETURN_MIN = Metric("return_min", "returns/min", "smallest return of the batch")
RETURN_STD = Metric("return_std", "returns/std", "standard deviation of the batch's returns")
LENGTH_MEAN = Metric("length_mean", "episodes/length_average", "mean trajectory length of the batch")
TRAJECTORIES = Metric("trajectories", "episodes/count", "complete trajectories in the batch")
STEPS_PER_SECOND = Metric("env_steps_per_second", "time/env_steps_per_second",
                          "env steps of the batch per second of sampling", in_row=False)
# Computed in the graph, by the update (the policy before the step: the one that sampled the batch).
LOSS = Metric("loss", "loss/pseudo_loss", "the masked pseudo-loss; only its gradient means something")
ENTROPY = Metric("entropy", "policy/entropy", "mean entropy of pi(.|s_t) over the real steps")
GRAD_NORM = Metric("grad_norm", "gradients/global_norm", "global L2 norm of the policy gradient")
# Recorded by the baselines that have them (blocs.baselines).
BASELINE_VALUE = Metric("baseline_value", "baseline/value", "mean b subtracted over the real steps")
EXPLAINED_VARIANCE = Metric("explained_variance", "baseline/explained_variance",
                            "1 - Var(Q - V) / Var(Q) of the value net before the epoch's fit")
VALUE_LOSS = Metric("value_loss", "loss/value", "mean squared error of the value net before the epoch's fit")

BATCH_METRICS = (RETURN_MEAN, RETURN_MAX, RETURN_MIN, RETURN_STD, LENGTH_MEAN, TRAJECTORIES, STEPS_PER_SECOND)
"""Recorded by :func:`batch_metrics` for every epoch."""
GRAPH_METRICS = (LOSS, ENTROPY, GRAD_NORM)
"""Recorded by every update."""
BASELINE_METRICS = (BASELINE_VALUE, EXPLAINED_VARIANCE, VALUE_LOSS)
"""The built-in baselines' metrics (each baseline records some of them)."""
PROGRESS = (EPOCH, ENV_STEPS, TRAJECTORIES, RETURN_MEAN, RETURN_STD, RETURN_MIN, RETURN_MAX, LENGTH_MEAN, LOSS,
            ENTROPY, SECONDS, GRAD_NORM, BATCH_STEPS, VECTOR_STEPS, IDLE_STEPS, TIME_SAMPLING, TIME_WEIGHTS,
            TIME_UPDATE, RETURN_LAST100, SOLVED_ENV_STEPS)
"""``progress.csv``'s built-in columns, in the file's order: the run-folder contract of docs/design.md first,
then the extras (the batch's steps, the timings). A new column goes at the end, with ``added=True``."""
PROGRESS_COLUMNS = tuple(column.key for column in PROGRESS)
"""Their names: the header of a new run's ``progress.csv``, before a baseline's metrics."""
ADDED_COLUMNS = frozenset(column.key for column in PROGRESS if column.added)
"""The columns an older run's ``progress.csv`` may lack and still resume."""
SCALAR_TAGS = tuple(m.tag for m in BATCH_METRICS + GRAPH_METRICS)
"""The TensorBoard scalars of every run; a baseline adds its own."""


def batch_metrics(batch, sample_seconds: float) -> dict:
    """The Python-side statistics of a :class:`blocs.batch.PaddedBatch`: {Metric: value}."""
    returns, lengths, env_steps = batch.returns, batch.lengths, batch.env_steps
    return {
        RETURN_MEAN: float(returns.mean()), RETURN_MAX: float(returns.max()), RETURN_MIN: float(returns.min()),
        RETURN_STD: float(returns.std()), LENGTH_MEAN: float(lengths.mean()), TRAJECTORIES: batch.num_trajectories,
        STEPS_PER_SECOND: env_steps / sample_seconds if sample_seconds > 0 else 0.0,
    }


def row_values(recorded: dict) -> dict:
    """{Metric: value} as {key: value}, for the progress row (TensorBoard-only metrics left out)."""
    return {metric.key: value for metric, value in recorded.items() if metric.in_row}
