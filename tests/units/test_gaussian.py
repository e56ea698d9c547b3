"""The Gaussian head against its closed form, clipping at the env boundary, observation normalisation."""
import math

import gymnasium as gym
import numpy as np
import pytest

import tests.envs  # noqa: F401  (registers BoxEcho-v0)
from agents.trainer import Trainer
from blocs.collector import Collector
from blocs.config import Config
from blocs.envs import check_spaces
from blocs.errors import UsageError
from blocs.normalizer import CLIP, VAR_EPSILON
from blocs.tf1 import tf, tf1

LOG_STD = np.array([-0.3, 0.4], np.float32)


def box_env(n=3):
    return gym.make_vec("BoxEcho-v0", num_envs=n, vectorization_mode="sync")


def box_config(**changes):
    return Config(name="test", env_id="BoxEcho-v0", epochs=2, batch_size=60, num_envs=3, seed=3,
                  hidden_sizes=(8,), histogram_every=1).replace(**changes)


@pytest.fixture
def agent():
    with Trainer(box_config(), env=box_env()) as trainer:
        agent = trainer.agent
        with agent.graph.as_default():
            agent.session.run(tf1.assign(agent.net.policy.log_std, LOG_STD))
        yield agent


def test_placeholders_and_variables(agent):
    act = agent.graph.get_tensor_by_name("inputs/act:0")
    assert act.dtype == tf.float32 and act.shape.as_list() == [None, None, 2]
    names = [v.op.name for v in agent.net.policy.variables]
    assert names == ["policy/dense_0/kernel", "policy/dense_0/bias", "policy/out/kernel", "policy/out/bias",
                     "policy/log_std"]
    assert agent.graph.get_tensor_by_name("sample_action/action:0") is agent.net.actions.sampled


def test_logp_and_entropy_match_the_closed_form(agent):
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(3, 4, 1)).astype(np.float32)
    act = (3 * rng.normal(size=(3, 4, 2))).astype(np.float32)
    mask = (np.arange(4)[None, :] < np.array([4, 2, 3])[:, None]).astype(np.float32)
    logp, entropy, mean = agent.session.run([agent.net.policy.logp, agent.net.policy.entropy, agent.net.policy.mean],
                                            {agent.net.inputs.obs: obs, agent.net.inputs.act: act,
                                             agent.net.inputs.mask: mask})
    std = np.exp(LOG_STD.astype(np.float64))
    density = np.exp(-0.5 * ((act - mean) / std) ** 2) / (std * math.sqrt(2 * math.pi))
    np.testing.assert_allclose(logp, mask * np.log(density).sum(-1), rtol=1e-5, atol=1e-5)  # 0 on padding
    expected_entropy = np.sum(0.5 * np.log(2 * math.pi * math.e * std ** 2))
    np.testing.assert_allclose(entropy, np.full((3, 4), expected_entropy), rtol=1e-6)


def test_gradient_of_logp_wrt_mean_is_the_score(agent):
    """d log N(a; mu, s) / d mu = (a - mu) / s^2, per component."""
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(2, 3, 1)).astype(np.float32)
    act = rng.normal(size=(2, 3, 2)).astype(np.float32)
    with agent.graph.as_default():
        grad = tf.gradients(tf.reduce_sum(agent.net.policy.logp), agent.net.policy.layers[-1].preactivation)[0]
    feed = {agent.net.inputs.obs: obs, agent.net.inputs.act: act, agent.net.inputs.mask: np.ones((2, 3), np.float32)}
    got, mean = agent.session.run([grad, agent.net.policy.mean], feed)
    np.testing.assert_allclose(got, ((act - mean) / np.exp(LOG_STD) ** 2).reshape(6, 2), rtol=1e-5, atol=1e-6)


def test_samples_follow_mean_and_std(agent):
    draws = 40000
    obs = np.full((draws, 1), 2.0, np.float32)
    actions = agent.act(obs)
    assert actions.shape == (draws, 2) and actions.dtype == np.float32
    mean = agent.act_deterministic(obs[:1])[0]
    std = np.exp(LOG_STD)
    np.testing.assert_allclose(actions.mean(0), mean, atol=4 * std.max() / math.sqrt(draws))
    np.testing.assert_allclose(actions.std(0), std, rtol=0.02)
    assert not np.array_equal(agent.act(obs[:100]), agent.act(obs[:100]))  # the counter moves the stream


def test_actions_reach_the_env_clipped_and_are_stored_raw():
    env = box_env(n=2)

    def wild(obs):  # far outside [-1, 1] x [0, 2], different at every step
        t = obs[:, 0]
        return np.stack([4.0 * t - 9.0, 3.0 - 2.0 * t], axis=1).astype(np.float32)

    batch = Collector(env, seed=0).collect(wild, 10)
    batch.check()
    assert batch.act.dtype == np.float32 and batch.act.shape[2] == 2
    for i in range(batch.num_trajectories):
        np.testing.assert_array_equal(batch.act[i, :5], wild(batch.obs[i, :5]))
    received = np.concatenate([np.stack(e.unwrapped.received) for e in env.envs])
    assert received[:, 0].min() == -1.0 and received[:, 0].max() == 1.0
    assert received[:, 1].min() == 0.0 and received[:, 1].max() == 2.0
    np.testing.assert_array_equal(batch.rew[:, :5], np.clip(batch.act[:, :5, 0], -1.0, 1.0))


def test_agent_trains_on_raw_samples_and_the_env_gets_clipped_ones():
    config = box_config(log_std_init=1.5)  # std 4.5: most draws fall outside the bounds
    with Trainer(config, env=box_env()) as trainer:
        agent = trainer.agent
        batch = trainer.collector.collect(agent.act, config.batch_size)
        real = batch.act[batch.mask > 0]
        assert np.abs(real[:, 0]).max() > 1.0  # the stored sample is not clipped
        np.testing.assert_array_equal(batch.rew[batch.mask > 0], np.clip(real[:, 0], -1.0, 1.0))
        rows = trainer.train()
    assert len(rows) == 2 and all(np.isfinite(r["loss"]) for r in rows)


def test_same_seed_same_numbers_for_box_actions():
    def run():
        with Trainer(box_config(), env=box_env()) as trainer:
            return [(r["return_mean"], r["loss"]) for r in trainer.train()]
    assert run() == run()


def test_normalizer_tracks_the_real_steps_and_is_saved(tmp_path):
    config = box_config(normalize_obs=True, epochs=3)
    with Trainer(config, env=box_env()) as trainer:
        agent = trainer.agent
        seen = []
        for _ in range(3):
            batch = trainer.collector.collect(agent.act, config.batch_size)
            agent.update(batch)
            seen.append(batch.obs[batch.mask > 0])
        seen = np.concatenate(seen).astype(np.float64)
        normalizer = agent.net.normalizer
        mean, var, count = agent.session.run([normalizer.mean, normalizer.var, normalizer.count])
        assert count == len(seen)
        np.testing.assert_allclose(mean, seen.mean(0), rtol=1e-10)
        np.testing.assert_allclose(var, seen.var(0), rtol=1e-10)
        obs = np.array([[[0.0], [4.0], [1e6]]], np.float32)
        normalized = agent.session.run(agent.net.normalizer.normalized, {agent.net.inputs.obs: obs})
        expected = np.clip((obs - mean) / np.sqrt(var + VAR_EPSILON), -CLIP, CLIP)
        np.testing.assert_allclose(normalized, expected, rtol=1e-5)
        probe = np.linspace(0, 5, 7, dtype=np.float32)[:, None]
        before = agent.act_deterministic(probe)
        path = agent.save(str(tmp_path / "ckpt" / "last"))
    with Trainer(config.replace(seed=11), env=box_env()) as fresh_trainer:
        fresh = fresh_trainer.agent
        fresh.restore(path)
        np.testing.assert_array_equal(fresh.session.run(fresh.net.normalizer.mean), mean)
        np.testing.assert_array_equal(fresh.act_deterministic(probe), before)


def test_padding_does_not_reach_the_normalizer():
    with Trainer(box_config(normalize_obs=True), env=box_env()) as trainer:
        agent = trainer.agent
        obs = np.array([[[1.0], [3.0]], [[5.0], [1e9]]], np.float32)
        mask = np.array([[1, 1], [1, 0]], np.float32)
        agent.session.run(agent.net.normalizer.update, {agent.net.inputs.obs: obs, agent.net.inputs.mask: mask})
        mean, var = agent.session.run([agent.net.normalizer.mean, agent.net.normalizer.var])
        np.testing.assert_allclose(mean, [3.0])
        np.testing.assert_allclose(var, [8.0 / 3.0])


@pytest.mark.parametrize("space, words", [
    (gym.spaces.MultiDiscrete([2, 3]), "action space MultiDiscrete([2 3]) (MultiDiscrete) is not supported"),
    (gym.spaces.Dict({"a": gym.spaces.Discrete(2)}), "(Dict) is not supported"),
    (gym.spaces.MultiBinary(3), "(MultiBinary) is not supported"),
    (gym.spaces.Box(-1, 1, shape=(2, 2)), "Box actions must be 1-D"),
])
def test_unsupported_action_spaces_are_named(space, words):
    obs_space = gym.spaces.Box(-1, 1, shape=(3,))
    with pytest.raises(UsageError) as info:
        check_spaces(obs_space, space, "MyEnv-v0")
    assert words in str(info.value) and "MyEnv-v0" in str(info.value)
    assert "Discrete and 1-D Box" in str(info.value) or "1-D" in str(info.value)


def test_a_nan_in_the_mean_stops_acting_with_its_name(agent):
    obs = np.full((2, int(agent.net.inputs.obs.shape[-1])), np.nan, np.float32)
    with pytest.raises(tf.errors.InvalidArgumentError, match="policy/mean"):
        agent.act(obs)


def test_a_failed_agent_build_closes_the_env():
    from blocs.errors import UsageError

    env = box_env()
    with pytest.raises(UsageError, match="baseline=optimal needs per-trajectory gradients"):
        Trainer(box_config(baseline="optimal"), env=env)
    assert env.closed
