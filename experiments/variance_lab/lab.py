"""The graph side of the lab: every estimator's policy-gradient vector on one batch, from a trained agent."""
from __future__ import annotations

import sys
from typing import Callable, NamedTuple, Sequence

import numpy as np
from tqdm import tqdm

from blocs import returns
from blocs.baselines import PolicyGraph, make_baseline
from blocs.baselines.mean import mean_baseline
from blocs.errors import UsageError
from experiments.variance_lab.estimators import Estimator, is_plug_in
from experiments.variance_lab.statistics import lab_rows


class GradientLab:
    """Adds the estimators' gradient ops to a trained agent's graph and evaluates them on batches.

    The optimal baselines are the agent's own bloc (:func:`blocs.baselines.optimal.optimal_baseline`); the
    value baseline is the agent's value net if it was trained with one, else a fresh one in scope ``value``.
    """

    def __init__(self, agent, estimators: Sequence[Estimator]):
        from blocs.baselines.optimal import optimal_baseline
        from blocs.baselines.value import ValueBaseline, value_function
        from blocs.tf1 import tf1

        self.agent = agent
        self.estimators = list(estimators)
        config = agent.config
        policy, rows, inputs = agent.net.policy, agent.net.rows, agent.net.inputs
        observations = agent.net.observations
        with agent.graph.as_default():
            self.optimal = {loo: optimal_baseline(policy.layers, policy.logp, inputs.mask, inputs.q_values,
                                                  policy.variables, leave_one_out=loo, rows=rows)
                            for loo in sorted({e.leave_one_out for e in self.estimators if e.baseline == "optimal"})}
            # Sum_i G_i for the fed weights: any optimal bloc has it; build one if none was asked for.
            self.sums = next(iter(self.optimal.values()), None) or optimal_baseline(
                policy.layers, policy.logp, inputs.mask, inputs.q_values, policy.variables, rows=rows)
            self.value = agent.baseline.net if isinstance(agent.baseline, ValueBaseline) else None
            if self.value is None and any(e.baseline == "value" for e in self.estimators):
                before = set(tf1.global_variables())
                self.value = value_function(inputs.obs, inputs.mask, config.value_hidden_sizes, config.activation,
                                            config.value_lr, features=observations)
                agent.session.run(tf1.variables_initializer([v for v in tf1.global_variables() if v not in before]))
            self.plug_ins = {e.name: self._plug_in(e) for e in self.estimators if is_plug_in(e.baseline)}

    def _plug_in(self, estimator: Estimator):
        """The estimator's baseline through :class:`blocs.baselines.Baseline`: built, initialised, started."""
        from blocs.tf1 import tf1

        agent = self.agent
        config = agent.config.replace(baseline=estimator.baseline, reward_to_go=estimator.reward_to_go,
                                      baseline_leave_one_out=False, normalize_advantages=False)
        baseline = make_baseline(config)
        if baseline.acts_on_gradient:
            raise UsageError(f"estimator {estimator.name!r}: the lab measures baselines that act on the weights; "
                             f"{estimator.baseline!r} acts on the gradient")
        before = set(tf1.global_variables())
        net = agent.net
        baseline.build(PolicyGraph(net.inputs, net.observations, net.policy, net.rows, net.loss))
        agent.session.run(tf1.variables_initializer([v for v in tf1.global_variables() if v not in before]))
        baseline.start(agent.session)
        return baseline

    def after_batch(self, batch) -> None:
        """Let the plug-in baselines learn from ``batch`` (after its gradients were computed)."""
        for baseline in self.plug_ins.values():
            baseline.after_update(batch)

    @property
    def uses_value(self) -> bool:
        return any(e.baseline == "value" for e in self.estimators)

    def _weights(self, estimator: Estimator, batch, raw: dict, values):
        w = raw[estimator.reward_to_go]
        if estimator.baseline == "mean":
            w = mean_baseline(w, batch, not estimator.reward_to_go, estimator.leave_one_out)
        elif estimator.baseline == "value":
            w = w - values * batch.mask
        elif estimator.name in self.plug_ins:
            w = self.plug_ins[estimator.name].weights(w, batch)
        return w.astype(np.float32)

    def gradients(self, batch, epoch: int = 0) -> dict:
        """{estimator name: [P] float64 gradient of J estimated on ``batch``} (ascent direction, 1/N scaling).

        A NaN or an Inf in an estimator's weights (on a real step) or in its gradient is a
        :class:`blocs.errors.NumericsError` naming the estimator, at ``epoch`` (the policy's training epochs):
        a statistic over non-finite samples would be printed as ``-``, and read as a result."""
        agent, cfg = self.agent, self.agent.config
        raw = {rtg: returns.weights(batch.rew, batch.mask, cfg.gamma, rtg) for rtg in (False, True)}
        values = agent.session.run(self.value.predictions, self.value.feed(batch)) if self.uses_value else None
        out = {}
        # One run per distinct weights array; the optimal baselines are fed the raw weights.
        groups: dict = {}
        for e in self.estimators:
            weights_side = ("none", False) if e.baseline == "optimal" else (e.baseline, e.leave_one_out)
            groups.setdefault((e.reward_to_go,) + weights_side, []).append(e)
        for members in groups.values():
            w = self._weights(members[0], batch, raw, values)
            _finite(w[batch.mask > 0], epoch, f"weights of the estimator(s) {', '.join(e.name for e in members)}")
            fetches = {"plain": self.sums.weighted_sum}
            for e in members:
                if e.baseline == "optimal":
                    fetches[e.name] = self.optimal[e.leave_one_out].estimate_sum
            feed = agent.net.inputs.feed(batch, w)
            result = agent.session.run(fetches, feed)
            for e in members:
                out[e.name] = result[e.name if e.baseline == "optimal" else "plain"] / batch.num_trajectories
                _finite(out[e.name], epoch, f"gradient estimate of the estimator {e.name}")
        return out

    def fit_value(self, batch) -> float:
        """Fit the value net on ``batch`` (after its gradients were computed); returns the explained variance
        of the predictions made before the fit."""
        agent = self.agent
        targets = returns.reward_to_go(batch.rew, batch.mask, agent.config.gamma).astype(np.float32)
        feed = self.value.feed(batch, targets)
        explained = float(agent.session.run(self.value.explained_variance, feed))
        for _ in range(agent.config.value_iters):
            agent.session.run(self.value.fit_op, feed)
        return explained


def _finite(values: np.ndarray, epoch: int, what: str) -> None:
    """NumericsError naming ``what`` when ``values`` hold a NaN or an Inf."""
    if not np.all(np.isfinite(values)):
        from blocs.errors import NumericsError

        raise NumericsError(epoch, what, f" ({'NaN' if np.any(np.isnan(values)) else 'Inf'}, in a measured batch)")


class Samples(NamedTuple):
    """What the measured batches gave: every estimator's gradients and the batches' own numbers."""
    gradients: dict
    """{estimator name: [M, P] gradient vectors, row m from batch m}."""
    returns: list
    trajectories: list
    explained: list
    """The value net's explained variance on each measured batch (empty without one)."""


def draw_samples(lab: GradientLab, trainer, batches: int, warmup: int, desc: str,
                 before_batch: Callable[[], None] = lambda: None) -> Samples:
    """Draw ``batches`` batches from the frozen policy (after ``warmup`` ones the value net alone learns from,
    if the lab has one) and compute every estimator's gradient on each; a progress bar on stderr.
    ``before_batch`` is called before each batch (a stop request raises there, between batches)."""

    agent, config = trainer.agent, trainer.config
    samples = Samples({e.name: [] for e in lab.estimators}, [], [], [])
    total = batches + (warmup if lab.uses_value else 0)
    with tqdm(total=total, desc=desc, unit="batch", file=sys.stderr, leave=False, disable=None) as bar:
        for i in range(total):
            before_batch()
            batch = trainer.collector.collect(agent.act, config.batch_size)
            measured = i >= total - batches
            if measured:
                for name, grad in lab.gradients(batch, trainer.epoch).items():
                    samples.gradients[name].append(grad)
                samples.returns.append(batch.returns.mean())
                samples.trajectories.append(batch.num_trajectories)
            lab.after_batch(batch)
            if lab.uses_value:
                ev = lab.fit_value(batch)
                if measured:
                    samples.explained.append(ev)
            bar.update(1)
    return samples


def measure_at(lab: GradientLab, trainer, k: int, batches: int, warmup: int, seed: int,
               before_batch: Callable[[], None] = lambda: None) -> list[dict]:
    """The rows of the frozen policy at K = ``k`` training epochs: one per estimator, with its statistics, the
    batches' mean return and trajectory count, and the value net's explained variance (NaN without one)."""
    samples = draw_samples(lab, trainer, batches, warmup, f"K={k} sampling", before_batch)
    _, measured_rows = lab_rows({name: np.stack(v) for name, v in samples.gradients.items()}, lab.estimators,
                                seed=seed)
    explained = samples.explained
    return [{"train_epochs": k, "return_mean": float(np.mean(samples.returns)),
             "trajectories_mean": float(np.mean(samples.trajectories)), **row,
             "value_explained_variance": float(np.mean(explained)) if explained else float("nan")}
            for row in measured_rows]
