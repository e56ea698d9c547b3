"""Baselines against hand-computed numbers; per-trajectory gradients and the optimal baseline against
tf.gradients taken one trajectory at a time."""
import numpy as np
import pytest

from agents.trainer import Trainer
from blocs import baselines, returns
from blocs.baselines.mean import mean_baseline
from blocs.baselines.value import ValueBaseline
from blocs.batch import pad_trajectories
from blocs.tf1 import tf
from tests.batches import random_batch_arrays

MASK = np.array([[1, 1], [1, 0]], np.float32)


class _Batch:
    mask = MASK


def test_mean_baseline_on_full_return_is_the_average_return():
    full = np.array([[3.0, 3.0], [1.0, 0.0]])  # r(tau) = 3 and 1 on every real step
    np.testing.assert_allclose(mean_baseline(full, _Batch, trajectory_level=True),
                               [[1.0, 1.0], [-1.0, 0.0]])  # b = 2
    # Leave-one-out: trajectory 0's b is trajectory 1's return and the other way round.
    np.testing.assert_allclose(mean_baseline(full, _Batch, trajectory_level=True, leave_one_out=True),
                               [[2.0, 2.0], [-2.0, 0.0]])


def test_mean_baseline_on_reward_to_go_is_the_average_per_step():
    rtg = np.array([[2.0, 1.0], [1.0, 0.0]])
    # b_0 = (2 + 1) / 2 over both trajectories; b_1 = 1 over the only trajectory with a step 1.
    np.testing.assert_allclose(mean_baseline(rtg, _Batch, trajectory_level=False),
                               [[0.5, 0.0], [-0.5, 0.0]])
    # Leave-one-out: b_00 = 1, b_10 = 2, and no other trajectory has a step 1, so b_01 = 0.
    np.testing.assert_allclose(mean_baseline(rtg, _Batch, trajectory_level=False, leave_one_out=True),
                               [[1.0, 1.0], [-1.0, 0.0]])


def test_normalize_advantages_over_real_steps_only():
    w = np.array([[1.0, 2.0, 3.0], [4.0, 99.0, 99.0]], np.float32)
    mask = np.array([[1, 1, 1], [1, 0, 0]], np.float32)
    out = baselines.normalize_advantages(w, mask)
    real = out[mask > 0]
    assert real.mean() == pytest.approx(0.0, abs=1e-6) and real.std() == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(real, (np.array([1, 2, 3, 4]) - 2.5) / np.std([1, 2, 3, 4]), rtol=1e-5)
    assert not out[mask == 0].any()


def test_value_baseline_subtracts_predictions_on_real_steps():
    batch = pad_trajectories([(np.zeros((2, 1)), [0, 1], [1.0, 1.0], True, False),
                              (np.zeros((1, 1)), [0], [1.0], True, False)], obs_dim=1)
    w = returns.reward_to_go(batch.rew, batch.mask)
    value = ValueBaseline((4,), "tanh", 1e-2, 1, 1.0)
    value.predict = lambda b: np.full(b.mask.shape, 0.5)
    np.testing.assert_allclose(value.weights(w, batch), [[1.5, 0.5], [0.5, 0.0]])


# --- graph side --------------------------------------------------------------------------------------------------

@pytest.fixture
def optimal_agent(small_config):
    config = small_config.replace(hidden_sizes=(5, 3), baseline="optimal", reward_to_go=False)
    with Trainer(config) as trainer:
        agent = trainer.agent
        yield agent


def one_at_a_time(agent, obs, act, mask):
    """g_i for each trajectory i from tf.gradients of its own sum of log-probabilities (numpy [N, P])."""
    with agent.graph.as_default():
        grads = tf.gradients(tf.reduce_sum(agent.net.inputs.mask * agent.net.policy.logp), agent.net.policy.variables)
    rows = []
    for i in range(obs.shape[0]):
        inputs = agent.net.inputs
        feed = {inputs.obs: obs[i:i + 1], inputs.act: act[i:i + 1], inputs.mask: mask[i:i + 1]}
        rows.append(np.concatenate([g.ravel() for g in agent.session.run(grads, feed)]))
    return np.array(rows, np.float64)


@pytest.fixture
def small_case(optimal_agent):
    rng = np.random.default_rng(5)
    obs, act, _, mask = random_batch_arrays(rng, [4, 2, 3, 1], 4)
    w = (rng.normal(size=mask.shape) * 3 + 5).astype(np.float32) * mask
    g = one_at_a_time(optimal_agent, obs, act, mask)
    feed = {optimal_agent.net.inputs.obs: obs, optimal_agent.net.inputs.act: act, optimal_agent.net.inputs.mask: mask,
            optimal_agent.net.inputs.q_values: w}
    return optimal_agent, feed, g, obs, act, mask, w


def test_per_trajectory_gradients_match_one_trajectory_at_a_time(small_case):
    agent, feed, g, obs, act, mask, w = small_case
    per = agent.baseline.graph.per_trajectory
    score, weighted = agent.session.run([per.score, per.weighted], feed)
    np.testing.assert_allclose(score, g, rtol=1e-4, atol=1e-6)
    # The weighted gradient of trajectory i: tf.gradients of sum_t w_it logp_it, one trajectory at a time.
    with agent.graph.as_default():
        grads = tf.gradients(tf.reduce_sum(agent.net.inputs.mask * agent.net.inputs.q_values * agent.net.policy.logp),
                             agent.net.policy.variables)
    for i in range(obs.shape[0]):
        inputs = agent.net.inputs
        one = {inputs.obs: obs[i:i + 1], inputs.act: act[i:i + 1], inputs.mask: mask[i:i + 1],
               inputs.q_values: w[i:i + 1]}
        expected = np.concatenate([x.ravel() for x in agent.session.run(grads, one)])
        np.testing.assert_allclose(weighted[i], expected, rtol=1e-4, atol=1e-6)


def test_optimal_baseline_matches_numpy_formula(small_case):
    agent, feed, g, obs, act, mask, w = small_case
    r = w[:, 0].astype(np.float64)  # full-return style: one number per trajectory on every step
    w_full = (r[:, None] * mask).astype(np.float32)
    feed[agent.net.inputs.q_values] = w_full
    b, estimate = agent.session.run([agent.baseline.graph.b, agent.baseline.graph.estimate_sum], feed)
    expected_b = (g ** 2 * r[:, None]).sum(0) / (g ** 2).sum(0)  # E[g^2 r] / E[g^2], per component
    np.testing.assert_allclose(b, expected_b, rtol=1e-4)
    np.testing.assert_allclose(estimate, (g * (r[:, None] - expected_b)).sum(0), rtol=1e-3, atol=1e-5)
    # The optimizer gets the gradient of the loss: minus the estimate over the number of real steps.
    loss_grads = agent.session.run(agent.baseline.loss_gradients, feed)
    np.testing.assert_allclose(np.concatenate([x.ravel() for x in loss_grads]), -estimate / mask.sum(),
                               rtol=1e-4, atol=1e-7)


def test_leave_one_out_optimal_baseline_matches_numpy(small_config):
    config = small_config.replace(hidden_sizes=(4,), baseline="optimal", reward_to_go=False,
                                  baseline_leave_one_out=True)
    rng = np.random.default_rng(6)
    obs, act, _, mask = random_batch_arrays(rng, [3, 3, 2, 1, 3], 3)
    r = rng.normal(size=5) + 4
    with Trainer(config) as trainer:
        agent = trainer.agent
        g = one_at_a_time(agent, obs, act, mask)
        feed = {agent.net.inputs.obs: obs, agent.net.inputs.act: act, agent.net.inputs.mask: mask,
                agent.net.inputs.q_values: (r[:, None] * mask).astype(np.float32)}
        b, estimate = agent.session.run([agent.baseline.graph.b, agent.baseline.graph.estimate_sum], feed)
    g2 = g ** 2
    expected_b = ((g2 * r[:, None]).sum(0) - g2 * r[:, None]) / (g2.sum(0) - g2)
    np.testing.assert_allclose(b, expected_b, rtol=1e-3)
    np.testing.assert_allclose(estimate, (g * (r[:, None] - expected_b)).sum(0), rtol=1e-3, atol=1e-5)


def test_baseline_scopes_only_when_asked(small_config):
    for baseline, present, absent in (("none", (), ("baseline", "value")), ("mean", (), ("baseline", "value")),
                                      ("optimal", ("baseline",), ("value",)), ("value", ("value",), ("baseline",))):
        with Trainer(small_config.replace(baseline=baseline)) as trainer:
            agent = trainer.agent
            scopes = {op.name.split("/")[0] for op in agent.graph.get_operations()}
        assert set(present) <= scopes and not set(absent) & scopes, (baseline, sorted(scopes))


def test_weights_with_normalisation_and_value_predictions(small_config):
    config = small_config.replace(baseline="mean", normalize_advantages=True)
    with Trainer(config) as trainer:
        agent = trainer.agent
        batch = trainer.collector.collect(agent.act, config.batch_size)
        w = agent.weights(batch).values
    real = w[batch.mask > 0]
    assert w.dtype == np.float32 and real.mean() == pytest.approx(0, abs=1e-5) and real.std() == pytest.approx(1, 1e-4)
    with Trainer(small_config.replace(baseline="value")) as trainer:
        agent = trainer.agent
        batch = trainer.collector.collect(agent.act, small_config.batch_size)
        v = agent.baseline.predict(batch)
        expected = returns.reward_to_go(batch.rew, batch.mask) - v * batch.mask
        np.testing.assert_allclose(agent.weights(batch).values, expected, rtol=1e-5, atol=1e-5)
        assert {v.op.name for v in agent.baseline.net.variables} == {
            "value/dense_0/kernel", "value/dense_0/bias", "value/out/kernel", "value/out/bias"}
        assert agent.baseline.net.targets.name == "value/targets:0"
