"""The probe ladder: a configuration (or a set of parts, as the bisect takes them) trained for a few seconds
on each of a ladder of tiny envs (:mod:`experiments.doctor_lab.probe_envs`), each isolating one capability,
stopping at the first it cannot learn.

A rung passes when the moving average of the batch mean return over ``window`` epochs reaches ``goal`` within
``epochs`` epochs of ``batch_size`` env steps; training stops as soon as it does. Every goal and budget is
measured over seeds (docs/doctor.md, "The probe ladder"; ``python -m tests.doctor_probes`` remeasures them).
Two ways of training, one criterion:

- a :class:`blocs.config.Config` (the train flags, a plug-in ``--baseline``): the project's
  :class:`agents.trainer.Trainer`, every rung;
- parts (``--part NAME=module:factory``, ``--inject BUG``): the bisect's reference loop
  (:func:`agents.reference.harness.train`) with those parts in it; its policy is categorical, so the continuous rung
  is left out.
"""
from __future__ import annotations

import dataclasses
import math
import time

from blocs.criterion import Criterion
from blocs.errors import NumericsError, UserCodeError
from experiments.doctor_lab.probe_envs import env_id


@dataclasses.dataclass(frozen=True)
class Probe:
    name: str
    env: str
    capability: str
    """What an implementation must get right to pass, in a few words."""
    parts: tuple
    """The bisect's parts that hold that capability, likeliest first."""
    goal: float
    window: int
    epochs: int
    batch_size: int
    num_envs: int
    random: float
    """The random policy's expected return (what a probe that learns nothing stays at)."""
    discrete: bool = True

    @property
    def env_id(self) -> str:
        return env_id(self.env)


LADDER = (
    Probe("one-action", "ProbeOneAction-v0", "the sign of the loss and the log-probability of the action taken",
          ("loss", "policy", "optimizer", "returns"), goal=0.9, window=3, epochs=25, batch_size=64, num_envs=8,
          random=0.5),
    Probe("observation", "ProbeObsAction-v0", "observations aligned with their actions (s_t stored with a_t, not "
          "s_{t+1})", ("collector", "batching", "placeholders", "policy"), goal=0.9, window=3, epochs=25,
          batch_size=64, num_envs=8, random=0.5),
    Probe("delayed-reward", "ProbeDelayed-v0", "the credit of a reward paid at the end reaching the step that "
          "earned it (returns, reward-to-go, discounting)", ("returns", "collector", "batching"), goal=0.9,
          window=3, epochs=25, batch_size=160, num_envs=8, random=0.5),
    Probe("unequal-lengths", "ProbeSurvive-v0", "episodes of unequal length in one batch (the padding and the "
          "mask)", ("batching", "loss", "returns", "collector"), goal=6.0, window=3, epochs=40, batch_size=160,
          num_envs=8, random=1.99),
    Probe("continuous", "ProbeContinuous-v0", "a Gaussian policy's log-probability and sampling (continuous "
          "actions)", (), goal=-0.25, window=3, epochs=60, batch_size=64, num_envs=8, random=-0.69,
          discrete=False),
    Probe("reward-scale", "ProbeSurvive1e3-v0", "rewards 1e3 times larger (what normalisation, a baseline and "
          "the optimizer should absorb)", ("optimizer", "returns", "loss"), goal=6e3, window=3, epochs=40,
          batch_size=160, num_envs=8, random=1.99e3),
)
BY_NAME = {probe.name: probe for probe in LADDER}


@dataclasses.dataclass(frozen=True)
class Outcome:
    probe: Probe
    passed: bool
    epoch: int | None
    """The epoch at which the criterion first held (0-based), or None."""
    best: float
    """The best moving average seen."""
    returns: list
    seconds: float
    error: str = ""
    """A failure that stopped the rung (a NaN/Inf, a part breaking its signature): it did not pass."""


def _best(returns: list, window: int) -> float:
    averages = [sum(returns[i - window + 1:i + 1]) / window for i in range(window - 1, len(returns))]
    finite = [a for a in averages if math.isfinite(a)]
    return max(finite) if finite else math.nan


def train_config(probe: Probe, config, seed: int) -> Outcome:
    """``config`` (its hyperparameters) trained by the project's Trainer on ``probe``'s env and budget."""
    from agents.trainer import Trainer
    start = time.perf_counter()
    run = config.replace(env_id=probe.env_id, batch_size=probe.batch_size, num_envs=probe.num_envs,
                         epochs=probe.epochs, seed=seed, name="probe", histogram_every=10 ** 6, record_every=0,
                         render_training=False)
    returns: list = []
    done = [False]

    def on_epoch(row, summaries):
        returns.append(float(row["return_mean"]))
        done[0] = _reached(returns, probe)

    error = ""
    try:
        with Trainer(run) as trainer:
            trainer.train(probe.epochs, [on_epoch], should_stop=lambda: done[0])
    except (NumericsError, UserCodeError) as exc:
        error = str(exc)
    return _outcome(probe, returns, start, error)


def _reached(returns: list, probe: Probe) -> bool:
    tail = returns[-probe.window:]
    return len(tail) == probe.window and sum(tail) / probe.window >= probe.goal


def _outcome(probe: Probe, returns: list, start: float, error: str) -> Outcome:
    passed = not error and _reached(returns, probe)
    return Outcome(probe, passed, len(returns) - 1 if passed else None, _best(returns, probe.window), returns,
                   time.perf_counter() - start, error)


def train_parts(probe: Probe, parts, config, seed: int) -> Outcome:
    """``parts`` (an :class:`agents.reference.harness.Parts`) in the bisect's reference loop on ``probe``'s env, with
    ``config``'s network, learning rate and discount."""
    from agents.reference import harness
    from agents.reference import parts as reference_parts
    start = time.perf_counter()
    settings = harness.Settings(env_id=probe.env_id, epochs=probe.epochs,
                                  criterion=Criterion(probe.goal, probe.window), batch_size=probe.batch_size,
                                  num_envs=probe.num_envs, hidden_sizes=tuple(config.hidden_sizes), lr=config.lr,
                                  gamma=config.gamma, checks=config.check_numerics)
    try:
        result = harness.train(parts, settings, seed)
    except (reference_parts.PartError, NumericsError, UserCodeError) as exc:
        return _outcome(probe, [], start, str(exc))
    return _outcome(probe, [float(r) for r in result.returns], start, "")


def ladder(config, seeds: tuple, parts=None, on_outcome=None) -> list[Outcome]:
    """Each rung on every seed, in ladder order, stopping after the first rung that fails on any seed; the
    outcomes run. With ``parts`` the continuous rung is left out (the reference's policy is categorical)."""
    outcomes = []
    for probe in LADDER:
        if parts is not None and not probe.discrete:
            continue
        failed = False
        for seed in seeds:
            outcome = train_config(probe, config, seed) if parts is None else train_parts(probe, parts, config, seed)
            outcomes.append(outcome)
            if on_outcome is not None:
                on_outcome(outcome, seed)
            if not outcome.passed:
                failed = True
                break
        if failed:
            break
    return outcomes
