"""The reference's parts against hand-computed numbers, the project's parts against the reference's on the
same inputs, and each injected bug doing exactly its one wrong thing while passing every check."""
import numpy as np
import pytest

import tests.envs  # noqa: F401  (registers Counter-v0)
from agents.reference import injected_bugs, project_parts
from agents.reference import harness, parts as reference_parts
from agents.reference.names import PART_NAMES
from blocs import checks
from blocs.config import Config
from blocs.criterion import Criterion
from blocs.envs import make_vector_env
from blocs.tf1 import tf, tf1
from tests.envs import reward_of

RNG = np.random.default_rng(0)


def counter_env(num_envs=3):
    return make_vector_env("Counter-v0", num_envs)


def random_act(obs):
    return RNG.integers(0, 2, size=len(obs))


def test_reference_returns_by_hand():
    rew = np.array([[1.0, 0.0, 2.0], [5.0, 0.0, 0.0]])
    mask = np.array([[1, 1, 1], [1, 0, 0]], np.float32)
    np.testing.assert_allclose(reference_parts.returns(rew, mask, 0.5), [[1.5, 1.0, 2.0], [5.0, 0.0, 0.0]])
    np.testing.assert_allclose(reference_parts.returns(rew, mask, 1.0), [[3.0, 2.0, 2.0], [5.0, 0.0, 0.0]])


def test_reference_batching_pads_with_zeros_and_masks():
    trajectories = [reference_parts.Trajectory(np.full((2, 2), 7, np.float32), np.array([1, 1], np.int32),
                                         np.array([1.0, 2.0]), True, False),
                    reference_parts.Trajectory(np.full((1, 2), 3, np.float32), np.array([1], np.int32),
                                         np.array([4.0]), False, True)]
    batch = reference_parts.batching(trajectories, 2)
    np.testing.assert_array_equal(batch.mask, [[1, 1], [1, 0]])
    np.testing.assert_array_equal(batch.rew, [[1, 2], [4, 0]])
    np.testing.assert_array_equal(batch.act, [[1, 1], [1, 0]])
    np.testing.assert_array_equal(batch.obs[1], [[3, 3], [0, 0]])


@pytest.mark.parametrize("collector_class", [reference_parts.Collector, project_parts.Collector])
def test_collectors_store_s_t_with_a_t_and_complete_trajectories(collector_class):
    env = counter_env()
    trajectories = collector_class(env, seed=3).collect(random_act, 40)
    checks.trajectories(trajectories, obs_dim=2)
    assert sum(len(tr[1]) for tr in trajectories) >= 40
    for obs, act, rew, terminated, truncated in trajectories:
        length = len(act)
        np.testing.assert_array_equal(obs[:, 0], np.arange(length))  # s_0 is a reset, s_t the step counter
        assert obs[0, 1] == length and terminated and not truncated
        np.testing.assert_array_equal(rew, reward_of(obs, act))  # r_{t+1} follows a_t in s_t
    env.close()


def test_the_next_obs_bug_stores_the_following_observation():
    env = counter_env()
    trajectories = injected_bugs.NextObsProjectCollector(env, seed=3).collect(random_act, 40)
    checks.trajectories(trajectories, obs_dim=2)  # silent: every check passes
    for obs, act, rew, _, _ in trajectories:
        np.testing.assert_array_equal(obs[:, 0], np.arange(1, len(act) + 1))
    env.close()


def some_trajectories():
    env = counter_env()
    trajectories = reference_parts.Collector(env, seed=1).collect(random_act, 30)
    env.close()
    assert len({len(tr[1]) for tr in trajectories}) > 1, "the test needs unequal lengths"
    return trajectories


def test_project_batching_and_returns_match_the_reference():
    trajectories = some_trajectories()
    ref, proj = reference_parts.batching(trajectories, 2), project_parts.batching(trajectories, 2)
    for field in ("obs", "act", "rew", "mask"):
        np.testing.assert_array_equal(getattr(ref, field), getattr(proj, field))
    for gamma in (1.0, 0.9):
        np.testing.assert_allclose(reference_parts.returns(ref.rew, ref.mask, gamma),
                                   project_parts.returns(proj.rew, proj.mask, gamma))


def test_the_batching_bugs_misplace_data_but_pass_the_checks():
    trajectories = some_trajectories()
    good = project_parts.batching(trajectories, 2)
    ragged = injected_bugs.ragged_batching(trajectories, 2)
    checks.padded_batch(ragged)
    np.testing.assert_array_equal(ragged.mask, good.mask)
    np.testing.assert_array_equal(ragged.rew, good.rew)
    short = int(np.argmin(good.lengths))
    assert not np.array_equal(ragged.act[short], good.act[short])
    np.testing.assert_array_equal(ragged.obs[short, -good.lengths[short]:], good.obs[short, :good.lengths[short]])

    ignored = injected_bugs.mask_ignored_batching(trajectories, 2)
    checks.padded_batch(ignored)
    assert ignored.mask.all()
    t_max = good.mask.shape[1]
    length = int(good.lengths[short])
    np.testing.assert_array_equal(ignored.rew[short, length:], np.full(t_max - length, good.rew[short, length - 1]))


def test_the_rtg_bug_weights_each_step_by_its_own_reward():
    rew = np.array([[1.0, 0.0, 2.0], [5.0, 0.0, 0.0]])
    mask = np.array([[1, 1, 1], [1, 0, 0]], np.float32)
    weights = injected_bugs.rtg_off_by_one(rew, mask)
    checks.weights(weights, mask)
    np.testing.assert_allclose(weights, rew)


def feed_graph(build, steps=3):
    """Build placeholders, policy and loss with ``build`` parts and return (session, tensors, feed)."""
    graph = tf.Graph()
    with graph.as_default():
        tf1.set_random_seed(0)
        ph = reference_parts.placeholders(*_spaces())
        pi = build["policy"](ph.obs, ph.act, 2, (8,))
        value = build["loss"](pi.logp, ph.q_values, ph.mask)
        init = tf1.global_variables_initializer()
    session = tf1.Session(graph=graph)
    session.run(init)
    rng = np.random.default_rng(1)
    feed = {ph.obs: rng.normal(size=(2, steps, 4)).astype(np.float32), ph.act: rng.integers(0, 2, (2, steps)),
            ph.q_values: np.array([[3, 2, 1], [1, 0, 0]], np.float32),
            ph.mask: np.array([[1, 1, 1], [1, 0, 0]], np.float32)}
    return session, ph, pi, value, feed


def _spaces():
    import gymnasium as gym
    return gym.spaces.Box(-1, 1, (4,), np.float32), gym.spaces.Discrete(2)


def test_project_loss_equals_the_reference_loss_and_the_sign_bug_flips_it():
    session, ph, pi, _, feed = feed_graph({"policy": project_parts.policy, "loss": reference_parts.loss})
    with session.graph.as_default():
        ref_value = reference_parts.loss(pi.logp, ph.q_values, ph.mask)
        proj_value = project_parts.make_loss()(pi.logp, ph.q_values, ph.mask)
        bug_value = injected_bugs.make_loss_sign()(pi.logp, ph.q_values, ph.mask)
    logp = session.run(pi.logp, feed)
    by_hand = -(logp * feed[ph.q_values] * feed[ph.mask]).sum() / feed[ph.mask].sum()
    r, p, b = session.run([ref_value, proj_value, bug_value], feed)
    assert r == pytest.approx(by_hand, rel=1e-5) and p == pytest.approx(by_hand, rel=1e-5)
    assert b == pytest.approx(-by_hand, rel=1e-5)


@pytest.mark.parametrize("policy", [reference_parts.policy, project_parts.policy, injected_bugs.stale_policy])
def test_policies_sample_valid_actions_and_give_log_probabilities(policy):
    session, ph, pi, _, feed = feed_graph({"policy": policy, "loss": reference_parts.loss})
    logp, action = session.run([pi.logp, pi.action], feed)
    assert logp.shape == (2, 3) and (logp < 0).all()
    assert action.shape == (2, 3) and set(np.unique(action)) <= {0, 1}
    assert all(v.name.startswith("policy/") for v in pi.variables)


def variables_behind(tensor):
    """Names of the variables a tensor is computed from."""
    seen, found, frontier = set(), set(), [tensor.op]
    while frontier:
        op = frontier.pop()
        if op.name in seen:
            continue
        seen.add(op.name)
        if op.type in ("VariableV2", "VarHandleOp"):
            found.add(op.name)
        frontier += [t.op for t in op.inputs] + list(op.control_inputs)
    return found


def test_the_stale_policy_samples_from_variables_the_optimizer_never_updates():
    for policy, stale in ((project_parts.policy, False), (injected_bugs.stale_policy, True)):
        with tf.Graph().as_default():
            ph = reference_parts.placeholders(*_spaces())
            pi = policy(ph.obs, ph.act, 2, (8,))
            behind_action = variables_behind(pi.action) - {"sample_counter/calls"}
            trained = {v.op.name for v in pi.variables}
        assert behind_action and trained
        assert behind_action.isdisjoint(trained) == stale, (behind_action, trained)


def test_every_bug_names_a_part_of_the_reference():
    assert set(injected_bugs.BUGS) >= {"next-obs", "ragged-batch", "rtg-off-by-one", "loss-sign", "mask-ignored",
                                        "stale-policy"}
    for bug in injected_bugs.BUGS.values():
        assert bug.part in PART_NAMES
        assert callable(bug.make(True))


def test_a_short_reference_run_reports_the_returns_counted_on_the_env():
    settings = harness.Settings.from_config(Config(epochs=5, batch_size=200, num_envs=4), Criterion(1e9))
    result = harness.train(harness.Parts(), settings, seed=0)
    assert not result.passed and result.epoch is None and len(result.returns) == 5
    assert all(8 <= r <= 200 for r in result.returns)
    assert result.best_average == pytest.approx(np.mean(result.returns))
    again = harness.train(harness.Parts(), settings, seed=0)
    assert again.returns == result.returns  # deterministic for a seed
