"""The gradient's signal-to-noise at a run's last checkpoint, measured with the variance lab's machinery.

The run's policy is restored from ``checkpoints/last``, :data:`BATCHES` batches of the run's own batch size are
drawn from it, and on each the run's own estimator (the reward-to-go or the full return, with the run's
baseline) gives one policy-gradient vector g_m (:class:`experiments.variance_lab.lab.GradientLab`). The ratio
(:func:`signal_to_noise`) is the squared norm of the expected gradient over the trace of one batch's
covariance: above 1 one batch's gradient points mostly where the expected one does, below it mostly noise.

This costs a TensorFlow import and the batches, so the doctor measures it only for a run its records leave
stalled (:func:`experiments.doctor_lab.rules.diagnose`); docs/doctor.md has the measured times.
"""
from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

from experiments.runs.layout import CHECKPOINT_DIR
from experiments.runs.run_checkpoints import of_run
from experiments.runs.training import build_trainer
from experiments.variance_lab.estimators import parse_estimators
from experiments.variance_lab.lab import GradientLab, draw_samples

BATCHES = 16
"""Batches drawn from the restored policy: enough for a ratio within about a factor 2 (docs/doctor.md)."""


@dataclasses.dataclass(frozen=True)
class Ratio:
    signal: float
    """||mean g||^2 - noise / M: an unbiased estimate of the squared norm of the expected gradient."""
    noise: float
    """The trace of the per-batch covariance: sum over parameters of the sample variance (ddof 1) of g_m."""
    ratio: float
    """signal / noise (0 when the noise is 0 and there is no signal); negative when no signal is detected."""
    batches: int


def signal_to_noise(gradients) -> Ratio:
    """The ratio of ``gradients`` ([M, P], one gradient vector per batch, M >= 2): with g the mean over the M
    batches and tr S the trace of their sample covariance, ``(||g||^2 - tr S / M) / tr S``. ||g||^2 alone
    overstates the signal by tr S / M (the mean's own noise); that part is taken off."""
    g = np.asarray(gradients, np.float64)
    if g.ndim != 2 or g.shape[0] < 2:
        raise ValueError(f"expected [M, P] gradients with M >= 2, got shape {g.shape}")
    m = g.shape[0]
    noise = float(g.var(axis=0, ddof=1).sum())
    signal = float(g.mean(axis=0) @ g.mean(axis=0)) - noise / m
    ratio = signal / noise if noise > 0 else (np.inf if signal > 0 else 0.0)
    return Ratio(signal, noise, float(ratio), m)


def estimator_name(config) -> str:
    """The variance lab's name of the run's own estimator: ``rtg`` or ``full``, then ``+`` its baseline
    (``+mean-loo`` and ``+optimal-loo`` for a leave-one-out one)."""
    name = "rtg" if config.reward_to_go else "full"
    if config.baseline == "none":
        return name
    loo = "-loo" if config.baseline_leave_one_out and config.baseline in ("mean", "optimal") else ""
    return f"{name}+{config.baseline}{loo}"


REFERENCE = "rtg+mean"
"""The lab's estimator measured beside the run's on the same batches: the reward-to-go less the batch mean, of
low variance on every corpus set-up. Its ratio tells a signal the run's estimator hides (the reference sees it)
from a policy whose gradient has no signal to see at this batch size (neither does)."""


@dataclasses.dataclass(frozen=True)
class Measurement:
    estimator: str
    ratio: Ratio
    reference: Ratio
    """The ratio of :data:`REFERENCE` on the same batches (the run's own when it is the reference)."""
    batch_size: int
    steps_per_batch: float
    trajectories_per_batch: float
    epochs_done: int
    """The epochs of training in the restored checkpoint."""
    return_mean: float
    """The restored policy's mean return over the measured batches."""
    seconds: float


class NotMeasured(Exception):
    """The run has no usable checkpoint, or its policy cannot be rebuilt (the reason, as one clause)."""


def measure(run_dir: str, config, batches: int = BATCHES) -> Measurement:
    """The ratio of the run's estimator at ``run_dir``'s last checkpoint (``config``: the run's), on ``batches``
    batches of its batch size; NotMeasured when there is no checkpoint or it does not fit the config."""
    t0 = time.perf_counter()
    info, prefix = _last_checkpoint(run_dir)
    name = estimator_name(config)
    estimators = [e for e in parse_estimators(f"{name},{REFERENCE}") if e.name in (name, REFERENCE)]
    trainer = build_trainer(config.replace(tf_threads=1))
    try:
        try:
            trainer.restore(prefix)
        except Exception as exc:  # a checkpoint of another graph: the config was edited since
            raise NotMeasured(f"its last checkpoint does not fit its config.json ({type(exc).__name__})") from None
        lab = GradientLab(trainer.agent, estimators)
        trainer.epoch = info.epochs_done
        steps, trajectories, returns = [], [], []
        collect = trainer.collector.collect

        def counted(act, size):
            batch = collect(act, size)
            steps.append(batch.env_steps)
            return batch

        trainer.collector.collect = counted
        samples = draw_samples(lab, trainer, batches, warmup=0, desc="gradient signal-to-noise")
        trajectories, returns = samples.trajectories, samples.returns
    finally:
        trainer.close()
    ratio = {n: signal_to_noise(np.stack(samples.gradients[n])) for n in (name, REFERENCE)}
    return Measurement(name, ratio[name], ratio[REFERENCE], config.batch_size,
                       float(np.mean(steps)), float(np.mean(trajectories)), info.epochs_done,
                       float(np.mean(returns)), time.perf_counter() - t0)


def _last_checkpoint(run_dir: str) -> tuple:
    """(the index entry, the ``Saver`` prefix) of ``run_dir``'s last checkpoint; NotMeasured without one."""

    if not os.path.isfile(os.path.join(run_dir, CHECKPOINT_DIR, "last.json")):
        raise NotMeasured("it has no checkpoint")  # before TensorFlow is imported
    from agents.checkpoint_store import CheckpointError
    store = of_run(run_dir)
    try:
        info = store.latest("last")
        prefix = store.resolve("last")
    except CheckpointError as exc:
        raise NotMeasured(f"its last checkpoint cannot be read ({exc})") from None
    if info is None:
        raise NotMeasured("it has no checkpoint")
    return info, prefix


def of_records(records) -> Measurement | None:
    """:func:`measure` on a run's records, for :func:`experiments.doctor_lab.rules.diagnose`; None (not
    measured) when the run has no usable checkpoint."""
    try:
        return measure(records.run_dir, records.config)
    except NotMeasured:
        return None
