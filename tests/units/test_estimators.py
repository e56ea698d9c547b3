"""Every estimator against the closed-form gradient of ConstantChain-v0: means, the O(1/N) bias of in-batch
baselines, and the variance ordering the essay claims. Fixed seeds; thresholds far from the measured values."""
import pickle

import numpy as np
import pytest

import tests.envs  # noqa: F401  (registers ConstantChain-v0)
from agents.trainer import Trainer
from blocs.config import Config
from blocs.tf1 import tf, tf1
from experiments.variance_lab.estimators import parse_estimators
from experiments.variance_lab.lab import GradientLab
from experiments.variance_lab.statistics import lab_rows
from tests.envs import chain_logit_gradient
from tests.helpers import made_once

N = 16          # trajectories per batch (16 sub-envs, one 3-step episode each)
M = 600         # independent batches from the frozen policy
WARMUP = 5      # batches the value net sees before the measured ones
Z_CI = 4.0      # per-component confidence bound, in standard errors (Bonferroni over ~18 components)
ESTIMATORS = "full,rtg,full+mean,full+mean-loo,full+optimal,full+optimal-loo,rtg+mean,rtg+value"
UNBIASED = ("full", "rtg", "full+mean-loo", "full+optimal-loo", "rtg+value")


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    """(true gradient, {estimator: its M gradients}, {estimator: the lab's row}), measured once in the whole test
    run (under pytest-xdist the workers share it, see :func:`tests.helpers.made_once`)."""
    def make(folder):
        with open(folder / "measured.pickle", "wb") as f:
            pickle.dump(measure(), f)

    folder, _ = made_once(tmp_path_factory, "estimators-measured", make)
    with open(folder / "measured.pickle", "rb") as f:
        return pickle.load(f)


def measure():
    config = Config(name="chain", env_id="tests.envs:ConstantChain-v0", batch_size=3 * N, num_envs=N,
                    hidden_sizes=(4,), seed=3, value_iters=5)
    with Trainer(config) as trainer:
        agent = trainer.agent
        with agent.graph.as_default():  # pi(1) ~ 0.2, so that the optimal and the mean baselines differ
            (bias,) = [v for v in agent.net.policy.variables if v.op.name == "policy/out/bias"]
            agent.session.run(bias.assign([0.0, -1.4]))
            direction = tf1.placeholder(tf.float32, [2])
            vjp = tf.gradients(tf.reduce_sum(agent.net.policy.logits[0, 0] * direction), agent.net.policy.variables)
        one = np.ones((1, 1, 1), np.float32)
        probs = agent.action_probabilities(one[0])[0]
        true = np.concatenate([g.ravel() for g in agent.session.run(
            vjp, {agent.net.inputs.obs: one, direction: chain_logit_gradient(probs)})])
        estimators = parse_estimators(ESTIMATORS)
        lab = GradientLab(agent, estimators)
        samples = {e.name: [] for e in estimators}
        for i in range(WARMUP + M):
            batch = trainer.collector.collect(agent.act, config.batch_size)
            assert batch.num_trajectories == N and set(batch.lengths) == {3}
            if i >= WARMUP:
                for name, grad in lab.gradients(batch).items():
                    samples[name].append(grad)
            lab.fit_value(batch)
    samples = {name: np.stack(rows) for name, rows in samples.items()}
    _, rows = lab_rows(samples, estimators)
    return true, samples, {row["estimator"]: row for row in rows}


def max_z(x, target):
    return np.abs((x.mean(0) - target) / (x.std(0, ddof=1) / np.sqrt(len(x)))).max()


def test_true_gradient_is_not_trivial(measured):
    true, _, _ = measured
    assert np.linalg.norm(true) > 0.5


@pytest.mark.parametrize("name", UNBIASED)
def test_unbiased_estimators_mean_is_within_ci_of_true_gradient(measured, name):
    true, samples, _ = measured
    assert max_z(samples[name], true) < Z_CI


@pytest.mark.parametrize("name", ["full+mean", "rtg+mean"])
def test_in_batch_mean_baseline_shrinks_the_gradient_by_one_over_n(measured, name):
    """E[estimate] = (1 - 1/N) grad J exactly for an in-batch average (the i = j terms); the lab shows it."""
    true, samples, rows = measured
    assert max_z(samples[name], (1 - 1 / N) * true) < Z_CI
    assert max_z(samples[name], true) > Z_CI  # the bias is visible, not hidden
    row = rows[name]
    assert row["moved_vs_ref"] and abs(row["shift_vs_ref"] + 1 / N) < 3 * row["shift_se_vs_ref"]


def test_lab_verdicts(measured):
    _, _, rows = measured
    assert rows["full+optimal"]["moved_vs_ref"]  # in-batch optimal: biased too
    for name in UNBIASED:
        assert not rows[name]["moved_vs_ref"], name
        assert not rows[name]["moved_vs_full"], name
    assert rows["full"]["variance_ratio"] == 1.0 and rows["full"]["cosine"] == pytest.approx(1.0)


def test_variance_orderings(measured):
    _, _, rows = measured
    var = {name: row["total_variance"] for name, row in rows.items()}
    assert rows["rtg"]["variance_ratio_high"] < 0.8  # reward-to-go: lower variance on a multi-step chain
    assert var["full"] > 10 * var["full+mean"]      # none >> mean: the rewards carry an offset
    assert var["full+optimal"] < 0.95 * var["full+mean"]  # mean > optimal for the trajectory-level estimator
