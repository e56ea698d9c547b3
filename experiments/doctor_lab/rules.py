"""The doctor's rules: one function per cause, each returning its :class:`Finding` (with the numbers that
made it fire) or None. :data:`RULES` lists them in rank order: the first that fires is the top finding.

Every threshold below was set between healthy and broken runs of the corpus (``tests/doctor_corpus.py``);
docs/doctor.md has the measurements. ``progress`` is a return as a fraction of the way from the random
policy's return to the run's target (0: random, 1: the target), or, without a target, as multiples of the
random return's size.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np

from experiments.doctor_lab.random_policy import RandomReturn
from experiments.doctor_lab.records import Records

ENOUGH_EPOCHS = 10
"""Before this many epochs no run is called not learning: healthy corpus runs are at progress 0.25 by then."""
NOT_LEARNING = 0.15
"""Best moving average below this progress: not learning (broken corpus runs at most 0.09, healthy ones at
least 0.72 after 30 epochs; the slowest healthy-but-slow one 0.34)."""
EARLY_EPOCHS = 3
ENTROPY_COLLAPSE = 0.30
"""Share of the first entropy lost within :data:`EARLY_EPOCHS` updates that means the steps are too big (lr
x5, x10, x100: 0.35, 0.58, 1.00; every other corpus run at most 0.18, healthy ones at most 0.16)."""
STILL_ENTROPY = 0.02
"""Largest change of the entropy, as a share of its first value, under which the policy has not moved (lr /100:
0.00; every run that moves at least 0.05)."""
COLLAPSE_KEPT = 0.5
"""A run that reached progress :data:`LEARNED` and whose last moving average keeps less than this share of its
best gain (over random) has collapsed (broken runs 0.35-0.36; healthy runs at least 0.75)."""
LEARNED = 0.3
DETERMINISTIC = 0.05
"""Share of its first entropy under which the last :data:`WINDOW` epochs' policy is nearly deterministic
(fast-cartpole at lr x5, seed 107, stalled: 0.032-0.046 from epoch 83 on; runs that went on to solve, while
below progress :data:`FAR`: at least 0.16, 0.06 with an entropy bonus)."""
FAR = 0.5
"""A nearly deterministic policy whose last moving average is below this progress is stuck far from its
target (the stalled run: at most 0.19; a solving run whose entropy dipped under :data:`DETERMINISTIC`: 0.88)."""
SPIKE = 30.0
"""An update whose gradient norm is this many times the median of the epochs before it, followed by a
collapse (the weights without an epsilon: 170; the highest of any other corpus run: see docs/doctor.md)."""
NO_GRADIENT = 1e-6
"""Median gradient norm below which the policy receives no gradient (broadcast weights: 2e-17; every other
run at least 0.026)."""
UNFIT_EV = 0.05
"""A learned baseline whose explained variance over the second half of the run stays at or below this does
not fit (corpus: 0.00 broken, 0.50 healthy)."""
LARGE_RETURNS = 1e3
"""Returns this large make a value net's squared-error fit, under Adam at its default step, hopeless in the
corpus (rewards x1e3: explained variance 0.00); the policy's own step is normalised by Adam and still learns."""
LOW_SIGNAL = 0.05
"""Signal-to-noise ratio of the run's own estimator (||E g||^2 over one batch's covariance trace, on
:data:`experiments.doctor_lab.gradient_noise.BATCHES` batches at the last checkpoint) below which a stalled
run is starved of signal (full return, tiny batches: at most 0.04; healthy runs still learning: at least 0.12)."""
WINDOW = 5


@dataclasses.dataclass(frozen=True)
class Finding:
    id: str
    severity: str
    """``error`` (the run cannot learn as it is), ``warning`` (it learns, worse than it could) or ``note``."""
    sentence: str
    evidence: str
    evidence_numbers: dict
    suggestion: str

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Facts:
    """What every rule reads: the records and the numbers derived from them once."""

    records: Records
    random: RandomReturn
    returns: np.ndarray
    average: np.ndarray
    """The trailing moving average of the return over :data:`WINDOW` epochs."""
    entropy: np.ndarray
    grad_norm: np.ndarray

    @classmethod
    def of(cls, records: Records, random: RandomReturn) -> "Facts":
        returns = records.column("return_mean")
        average = np.array([returns[max(0, i - WINDOW + 1):i + 1].mean() for i in range(len(returns))], dtype=float)
        return cls(records, random, returns, average, records.column("entropy"), records.column("grad_norm"))

    def progress(self, value: float) -> float:
        target = self.records.target
        if target is not None and target.threshold > self.random.mean:
            return (value - self.random.mean) / (target.threshold - self.random.mean)
        return (value - self.random.mean) / max(abs(self.random.mean), 1e-9)

    @property
    def best(self) -> float:
        return float(np.nanmax(self.average))

    @property
    def best_epoch(self) -> int:
        return int(np.nanargmax(self.average))

    @property
    def last(self) -> float:
        return float(self.average[-1])

    @property
    def epochs(self) -> int:
        return len(self.returns)


def _config_flag(facts: Facts, name: str) -> object:
    return getattr(facts.records.config, name)


def numerics(f: Facts) -> Finding | None:
    reason = f.records.reason
    if f.records.status != "failed" or "NaN or Inf" not in reason:
        return None
    return Finding("numerics", "error", "Training stopped on a NaN or Inf.",
                   f"run.json: the last session failed: {reason}; {f.epochs} epoch(s) were completed",
                   {"epochs": f.epochs}, "the message names the tensor: for the weights or rewards, check the env "
                   "and the code that computes them; for a gradient, lower --lr or scale the rewards down; the "
                   "completed epochs can be resumed once it is fixed")


def no_gradient(f: Facts) -> Finding | None:
    """Only the epochs whose episodes' returns differ count: when every episode of a batch has the same
    return (a solved CartPole's 200s), a baseline leaves weights of 0, and no gradient is the right answer."""
    spread = f.records.column("return_std")
    counted = f.grad_norm[~(spread == 0)]  # a record without the column (NaN) counts every epoch
    if counted.size == 0:
        return None
    median = float(np.nanmedian(counted))
    if not median < NO_GRADIENT:
        return None
    return Finding("no-gradient", "error", "The policy receives no gradient: its weights are (nearly) all zero.",
                   f"grad_norm: median {median:.2g} over {counted.size} epochs whose episodes' returns differ "
                   f"(below {NO_GRADIENT:g})",
                   {"grad_norm_median": median},
                   "print the weights of one batch: a baseline equal to the weights, or a broadcast that "
                   "averages them away ([N] against [N, 1]), leaves nothing to learn from")


def _spike(f: Facts) -> tuple[float, int]:
    best, at = 0.0, -1
    for t in range(EARLY_EPOCHS, f.epochs):
        before = np.nanmedian(f.grad_norm[:t])
        if before > 0 and f.grad_norm[t] / before > best:
            best, at = float(f.grad_norm[t] / before), t
    return best, at


def _kept(f: Facts) -> float:
    gain = f.best - f.random.mean
    return (f.last - f.random.mean) / gain if gain > 0 else math.nan


def exploding_gradients(f: Facts) -> Finding | None:
    ratio, at = _spike(f)
    kept = _kept(f)
    if ratio < SPIKE or not kept < COLLAPSE_KEPT:
        return None
    return Finding("exploding-gradients", "error", "One update's gradient was far larger than the others, and the "
                   "return fell after it.",
                   f"grad_norm at epoch {at}: {f.grad_norm[at]:.3g}, {ratio:.0f}x the median of the epochs before "
                   f"it ({np.nanmedian(f.grad_norm[:at]):.3g}); the {WINDOW}-epoch average return went from "
                   f"{f.best:.1f} (epoch {f.best_epoch}) to {f.last:.1f}",
                   {"epoch": at, "grad_norm": float(f.grad_norm[at]), "ratio": ratio, "best": f.best, "last": f.last},
                   "look at what scales the weights at that epoch (a division without an epsilon, rewards that "
                   "grow); --normalize-advantages bounds them; a lower --lr limits the damage of one step")


def learning_rate_too_high(f: Facts) -> Finding | None:
    if f.epochs <= EARLY_EPOCHS:
        return None
    lost = (f.entropy[0] - f.entropy[EARLY_EPOCHS]) / f.entropy[0] if f.entropy[0] > 0 else 0.0
    kept = _kept(f)
    stalls = f.progress(f.best) < NOT_LEARNING or kept < COLLAPSE_KEPT
    if lost < ENTROPY_COLLAPSE or not stalls:
        return None
    lr = _config_flag(f, "lr")
    return Finding("learning-rate-too-high", "error", "The policy became nearly deterministic within a few updates "
                   "while the return stalled or fell: the steps are too big.",
                   f"entropy {f.entropy[0]:.3f} at epoch 0, {f.entropy[EARLY_EPOCHS]:.3f} at epoch {EARLY_EPOCHS} "
                   f"({lost:.0%} lost; healthy runs lose at most 16%); return: best {WINDOW}-epoch average "
                   f"{f.best:.1f}, last {f.last:.1f}, random {f.random.mean:.1f}",
                   {"entropy_start": float(f.entropy[0]), "entropy_early": float(f.entropy[EARLY_EPOCHS]),
                    "entropy_lost": float(lost), "best": f.best, "last": f.last, "lr": lr},
                   f"lower the learning rate: --lr {lr / 10:g} (it is {lr:g})")


def collapse_after_learning(f: Facts) -> Finding | None:
    kept = _kept(f)
    if f.progress(f.best) < LEARNED or not kept < COLLAPSE_KEPT or f.best_epoch >= f.epochs - WINDOW:
        return None
    lr = _config_flag(f, "lr")
    return Finding("collapse-after-learning", "error", "The return reached a high level, fell, and did not recover.",
                   f"{WINDOW}-epoch average return {f.best:.1f} at epoch {f.best_epoch}, {f.last:.1f} at the last "
                   f"epoch {f.epochs - 1} ({kept:.0%} of the gain over random {f.random.mean:.1f} kept)",
                   {"best": f.best, "best_epoch": f.best_epoch, "last": f.last, "kept": kept},
                   f"use the run's 'best' checkpoint (python -m experiments.play {f.records.shown}); to keep "
                   f"learning stable, lower --lr (it is {lr:g}) or add --baseline mean --normalize-advantages")


def deterministic_too_early(f: Facts) -> Finding | None:
    """A run that never learned (best progress under :data:`NOT_LEARNING`) is not-learning's: a lost minus
    sign drives the policy deterministic too."""
    target = f.records.target
    if target is None or f.epochs < ENOUGH_EPOCHS or not f.entropy[0] > 0:
        return None
    entropy = float(np.nanmean(f.entropy[-WINDOW:]))
    left, progress = entropy / f.entropy[0], f.progress(f.last)
    if not left < DETERMINISTIC or progress >= FAR or f.progress(f.best) < NOT_LEARNING:
        return None
    lr = _config_flag(f, "lr")
    return Finding("deterministic-too-early", "error", "The policy became nearly deterministic far below its "
                   "target: it no longer explores, so its gradient cannot bring it back.",
                   f"entropy {f.entropy[0]:.3f} at epoch 0, {entropy:.3f} over the last {WINDOW} epochs ({left:.1%} "
                   f"of it, under {DETERMINISTIC:.0%}); {WINDOW}-epoch average return {f.last:.1f} at the last epoch "
                   f"(best {f.best:.1f} at epoch {f.best_epoch}): {progress:.2f} of the way from random "
                   f"({f.random.mean:.1f}) to the target {target.threshold:g}",
                   {"entropy_start": float(f.entropy[0]), "entropy_last": entropy, "entropy_left": left,
                    "last": f.last, "best": f.best, "progress": progress, "lr": lr},
                   f"train it again from the start (resuming keeps the deterministic policy) with a lower learning "
                   f"rate: --lr {lr / 5:g} (it is {lr:g}), or an entropy bonus that keeps it exploring "
                   f"(--entropy-coef 0.01; it is {_config_flag(f, 'entropy_coef'):g})")


def _value_fit(f: Facts) -> float | None:
    if _config_flag(f, "baseline") != "value":
        return None
    ev = f.records.column("explained_variance")
    half = ev[len(ev) // 2:]
    return float(np.nanmedian(half)) if np.isfinite(half).any() else None


def reward_scale(f: Facts) -> Finding | None:
    ev = _value_fit(f)
    size = float(np.nanmedian(np.abs(f.returns)))
    if ev is None or ev > UNFIT_EV or size < LARGE_RETURNS:
        return None
    return Finding("reward-scale", "warning", "The returns are so large that the value baseline cannot fit them.",
                   f"explained_variance: median {ev:.3f} over the second half of the run; returns of "
                   f"{size:.3g} in size (the policy's step is normalised by Adam; the value net's fit is not)",
                   {"explained_variance": ev, "return_size": size},
                   "add --normalize-advantages, or scale the env's rewards down (by about "
                   f"{10 ** round(math.log10(size / 100)):g}), so the value net's targets are of order 1 to 100")


def baseline_not_fitting(f: Facts) -> Finding | None:
    ev = _value_fit(f)
    if ev is None or ev > UNFIT_EV:
        return None
    return Finding("baseline-not-fitting", "warning", "The learned value baseline does not fit the returns: it "
                   "subtracts noise, not a baseline.",
                   f"explained_variance: median {ev:.3f} over the second half of the run (at or below "
                   f"{UNFIT_EV}; a fitting one is near 0.5)",
                   {"explained_variance": ev, "value_lr": _config_flag(f, "value_lr")},
                   f"check --value-lr (it is {_config_flag(f, 'value_lr'):g}) and --value-iters "
                   f"({_config_flag(f, 'value_iters')}), or use --baseline mean")


def learning_rate_too_low(f: Facts) -> Finding | None:
    if f.epochs < ENOUGH_EPOCHS or f.entropy[0] <= 0:
        return None
    moved = float(np.nanmax(np.abs(f.entropy - f.entropy[0])) / f.entropy[0])
    if moved >= STILL_ENTROPY or f.progress(f.best) >= NOT_LEARNING:
        return None
    lr = _config_flag(f, "lr")
    return Finding("learning-rate-too-low", "error", "Neither the entropy nor the return moves: the steps are too "
                   "small.",
                   f"entropy within {moved:.1%} of its first value {f.entropy[0]:.3f} over {f.epochs} epochs; best "
                   f"{WINDOW}-epoch average return {f.best:.1f}, random {f.random.mean:.1f}",
                   {"entropy_moved": moved, "best": f.best, "random": f.random.mean, "lr": lr},
                   f"raise the learning rate: --lr {lr * 10:g} (it is {lr:g})")


def not_learning(f: Facts) -> Finding | None:
    if f.epochs < ENOUGH_EPOCHS or f.progress(f.best) >= NOT_LEARNING:
        return None
    config = f.records.config
    return Finding("not-learning", "error", "The return is no better than the random policy's.",
                   f"best {WINDOW}-epoch average return {f.best:.1f} (epoch {f.best_epoch}) in {f.epochs} epochs; "
                   f"random policy {f.random.text()}"
                   + (f"; target {f.records.target.threshold:g}" if f.records.target else ""),
                   {"best": f.best, "random": f.random.mean, "epochs": f.epochs},
                   f"find the broken part by elimination: python -m experiments.bisect --env {config.env_id} (your "
                   f"own parts with --part NAME=module:factory); if every part passes, the set-up is at fault: "
                   f"the learning rate (it is {config.lr:g}), the batch, the env's rewards")


def slow_but_learning(f: Facts) -> Finding | None:
    target = f.records.target
    if target is None or f.best >= target.threshold or f.epochs < ENOUGH_EPOCHS \
            or f.progress(f.best) < NOT_LEARNING:
        return None
    half = f.returns[f.epochs // 2:]
    slope = float(np.polyfit(np.arange(len(half)), half, 1)[0])
    if slope <= 0:
        return None
    planned = int(_config_flag(f, "epochs"))
    left = max(planned - f.epochs, 0)
    projected = f.last + slope * left
    if projected >= target.threshold:
        return None
    needed = math.ceil((target.threshold - f.last) / slope)
    return Finding("slow-but-learning", "warning", "It learns, but at this rate it will not reach its target within "
                   "its epochs.",
                   f"{WINDOW}-epoch average return {f.last:.1f} at epoch {f.epochs - 1}, rising {slope:.2f} per epoch "
                   f"over the last {len(half)}; at that rate {projected:.1f} by epoch {planned - 1}, target "
                   f"{target.threshold:g} ({target.source}) about {needed} epochs from now",
                   {"last": f.last, "slope": slope, "projected": projected, "target": target.threshold,
                    "epochs_needed": needed},
                   f"train longer (python -m experiments.train --resume {f.records.shown} --epochs "
                   f"{f.epochs + needed}), or learn faster: a larger --lr (it is {_config_flag(f, 'lr'):g}), "
                   f"the reward-to-go, a baseline")


def stalls_unexplained(f: Facts, found: list[Finding]) -> bool:
    """The records leave the run below its target with no cause but slowness: the gradient's noise is worth
    measuring. A run that never learned (best progress under :data:`NOT_LEARNING`) is not-learning's, whose
    bisect tells a broken part from a set-up: with no signal at all (rewards that ignore the actions) or a
    policy driven below random by a bug, the ratio is as low as a starved run's."""
    target = f.records.target
    return target is not None and f.epochs >= ENOUGH_EPOCHS and f.best < target.threshold \
        and f.progress(f.best) >= NOT_LEARNING and all(finding.id == "slow-but-learning" for finding in found)


def high_variance_gradient(f: Facts, m) -> Finding | None:
    """``m``: the :class:`experiments.doctor_lab.gradient_noise.Measurement` at the run's last checkpoint."""
    ratio = m.ratio.ratio
    if not ratio < LOW_SIGNAL:
        return None
    config = f.records.config
    advice = [f"a larger batch: --batch-size {config.batch_size * 10} (it is {config.batch_size}; the ratio grows "
              f"with the batch's trajectories)"]
    if not config.reward_to_go:
        advice.append("the reward-to-go (--reward-to-go, the default; the run uses --full-return)")
    if config.baseline == "none":
        advice.append("a baseline (--baseline mean)")
    return Finding("high-variance-gradient", "error", "The gradient is mostly noise: one batch's estimate points "
                   "nowhere in particular, so the updates wander instead of climbing.",
                   f"signal-to-noise {ratio:.3f} (||E g||^2 / trace of one batch's covariance, below {LOW_SIGNAL}) "
                   f"of the run's estimator {m.estimator}, measured on {m.ratio.batches} batches of "
                   f"{m.steps_per_batch:.0f} steps ({m.trajectories_per_batch:.1f} trajectories) from the last "
                   f"checkpoint (epoch {m.epochs_done}, return {m.return_mean:.1f}); rtg+mean on the same "
                   f"batches: {m.reference.ratio:.3f}; best {WINDOW}-epoch average return {f.best:.1f}, target "
                   f"{f.records.target.threshold:g}",
                   {"signal_to_noise": ratio, "signal": m.ratio.signal, "noise": m.ratio.noise,
                    "batches": m.ratio.batches, "estimator": m.estimator, "steps_per_batch": m.steps_per_batch,
                    "trajectories_per_batch": m.trajectories_per_batch, "reference_signal_to_noise":
                    m.reference.ratio, "epochs_done": m.epochs_done},
                   "lower the gradient's variance: " + "; ".join(advice))


RULES: tuple[Callable[[Facts], Finding | None], ...] = (
    numerics, no_gradient, exploding_gradients, learning_rate_too_high, collapse_after_learning,
    deterministic_too_early, reward_scale, baseline_not_fitting, learning_rate_too_low, not_learning, slow_but_learning)
"""In rank order."""


HIDES = {"no-gradient": {"learning-rate-too-low", "not-learning"},
         "learning-rate-too-high": {"not-learning", "deterministic-too-early"},
         "deterministic-too-early": {"slow-but-learning"}, "learning-rate-too-low": {"not-learning"},
         "reward-scale": {"baseline-not-fitting"}}
"""A cause that explains another one's symptom hides it: the lower one would only restate it."""


def diagnose(facts: Facts, measure: Callable | None = None) -> list[Finding]:
    """Every finding, the top one first. A run stopped by a NaN/Inf before two epochs has only that one.

    ``measure(records)`` gives the gradient's signal-to-noise at the run's last checkpoint (a
    :class:`experiments.doctor_lab.gradient_noise.Measurement`, or None when it cannot be measured); it is
    called only for a run :func:`stalls_unexplained` (it costs TensorFlow and a few batches), and a
    ``high-variance-gradient`` finding ranks above slow-but-learning. Without it that rule is not run."""
    if facts.epochs < 2:
        return [finding for finding in [numerics(facts)] if finding is not None]
    found = [finding for rule in RULES if (finding := rule(facts)) is not None]
    if measure is not None and stalls_unexplained(facts, found):
        measured = measure(facts.records)
        finding = high_variance_gradient(facts, measured) if measured is not None else None
        found = ([finding] if finding is not None else []) + found
    hidden = set().union(*(HIDES.get(finding.id, set()) for finding in found))
    return [finding for finding in found if finding.id not in hidden]
