"""blocs.fast_paths computes what the plain blocs compute: the same loss and gradients to float tolerance."""
import numpy as np
import pytest

from agents.reinforce import ReinforceAgent
from blocs.config import Config
from blocs.envs import make_vector_env
from blocs.tf1 import tf
from tests.batches import random_batch_arrays


def agents_on_and_off(config, tmp_path):
    env = make_vector_env(config.env_id, 1)
    spaces = env.single_observation_space, env.single_action_space
    env.close()
    fast = ReinforceAgent(config.replace(fast_paths=True), *spaces)
    plain = ReinforceAgent(config.replace(fast_paths=False), *spaces)
    plain.restore(fast.save(str(tmp_path / "same")))  # the same parameters in both
    return fast, plain


def loss_and_gradients(agent, feed):
    net = agent.net
    variables = net.policy.variables
    with agent.graph.as_default():
        gradients = getattr(agent.baseline, "loss_gradients", None) or tf.gradients(net.loss.total, variables)
        value = getattr(agent.baseline, "net", None)
        if value is not None:
            gradients = gradients + tf.gradients(value.loss, value.variables)
    inputs = net.inputs
    fed = {inputs.obs: feed["obs"], inputs.act: feed["act"], inputs.q_values: feed["w"], inputs.mask: feed["mask"]}
    if value is not None:
        fed[value.targets] = feed["w"]
    return agent.session.run([net.loss.total, gradients], fed)


@pytest.mark.parametrize("changes", [{}, {"baseline": "optimal", "hidden_sizes": (16, 8)}, {"baseline": "value"},
                                     {"normalize_obs": True}])
def test_fast_paths_give_the_plain_loss_and_gradients(tmp_path, changes):
    config = Config(env_id="CartPole-v0", hidden_sizes=(32,), seed=3).replace(**changes)
    fast, plain = agents_on_and_off(config, tmp_path)
    with fast, plain:
        assert fast.net.rows is not None and plain.net.rows is None
        assert "policy/real_steps/rows" in {op.name for op in fast.graph.get_operations()}
        assert not any(op.name.startswith("policy/real_steps") for op in plain.graph.get_operations())
        obs, act, w, mask = random_batch_arrays(np.random.default_rng(0), [7, 1, 4, 7], 7)
        feed = dict(obs=obs, act=act, w=w * mask, mask=mask)
        loss_fast, grads_fast = loss_and_gradients(fast, feed)
        loss_plain, grads_plain = loss_and_gradients(plain, feed)
    assert loss_fast == pytest.approx(loss_plain, rel=1e-5)
    assert len(grads_fast) == len(grads_plain)
    for g_fast, g_plain in zip(grads_fast, grads_plain):
        np.testing.assert_allclose(g_fast, g_plain, rtol=1e-4, atol=1e-6)


def test_fast_paths_on_a_gaussian_policy(tmp_path):
    import tests.envs  # noqa: F401  (registers BoxEcho-v0)

    config = Config(env_id="BoxEcho-v0", hidden_sizes=(16,), seed=5)
    fast, plain = agents_on_and_off(config, tmp_path)
    with fast, plain:
        rng = np.random.default_rng(1)
        obs, _, w, mask = random_batch_arrays(rng, [5, 2], 5, obs_dim=fast.net.inputs.obs.shape[-1])
        act = rng.normal(size=mask.shape + (int(fast.net.inputs.act.shape[-1]),)).astype(np.float32)
        feed = dict(obs=obs, act=act, w=w * mask, mask=mask)
        (loss_fast, grads_fast), (loss_plain, grads_plain) = (loss_and_gradients(a, feed) for a in (fast, plain))
    assert loss_fast == pytest.approx(loss_plain, rel=1e-5)
    for g_fast, g_plain in zip(grads_fast, grads_plain):
        np.testing.assert_allclose(g_fast, g_plain, rtol=1e-4, atol=1e-6)


def test_the_narrowing_gradient_is_only_on_narrowing_layers(tmp_path):
    fast, plain = agents_on_and_off(Config(hidden_sizes=(64,)), tmp_path)
    with fast, plain:
        fast_ops = {op.name: op for op in fast.graph.get_operations()}
        # The output layer [64, 2] narrows: its kernel gradient is a transposed matmul; the hidden one is not.
        assert any(name.startswith("optimizer/gradients") and op.type == "Transpose"
                   for name, op in fast_ops.items())
        assert not any(op.type == "Transpose" for op in plain.graph.get_operations()
                       if op.name.startswith("optimizer/gradients"))


@pytest.mark.parametrize("env_id, changes", [("CartPole-v0", {}), ("CartPole-v0", {"normalize_obs": True}),
                                             ("InvertedPendulum-v5", {"log_std_init": -0.5})])
def test_lean_acting_draws_the_plain_actions(tmp_path, env_id, changes):
    fast, plain = agents_on_and_off(Config(env_id=env_id, hidden_sizes=(16,), seed=5).replace(**changes), tmp_path)
    assert fast.net.lean_acting is not None and plain.net.lean_acting is None
    obs = np.random.default_rng(0).normal(size=(7, int(fast.net.inputs.obs.shape[-1])))
    obs = obs.astype(fast.net.lean_acting.obs.dtype.as_numpy_dtype)  # float64 for MuJoCo, fed as it comes
    for _ in range(5):
        np.testing.assert_array_equal(fast.act(obs), plain.act(obs))
    np.testing.assert_array_equal(fast.draw(obs, 3), plain.draw(obs, 3))
    assert fast.random_state() == plain.random_state() == {"sample_calls": 5}


def test_fast_paths_off_is_the_plain_collector_and_the_same_batches():
    from agents.trainer import Trainer
    from blocs.collector import Collector
    from blocs.overlapped import OverlappedCollector

    config = Config(env_id="Acrobot-v1", hidden_sizes=(16,), seed=2, num_envs=6, batch_size=300)
    with Trainer(config) as fast, Trainer(config.replace(fast_paths=False)) as plain:
        assert isinstance(fast.collector, OverlappedCollector) and fast.collector.half == 3
        assert type(plain.collector) is Collector
        fast.collector.timed = False  # overlap every batch (Acrobot's vector env is a SyncVectorEnv)
        for _ in range(2):
            a, b = fast.collector.collect(fast.acting(), 300), plain.collector.collect(plain.acting(), 300)
            np.testing.assert_array_equal(a.obs, b.obs)
            np.testing.assert_array_equal(a.act, b.act)
        assert fast.random_state() == plain.random_state()
