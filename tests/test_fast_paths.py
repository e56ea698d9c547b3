"""blocs.fast_paths computes what the plain blocs compute: the same loss and gradients to float tolerance."""
import numpy as np
import pytest

from agents import ReinforceAgent
from blocs.config import Config
from blocs.envs import make_vector_env
from blocs.tf1 import tf
from tests.test_graph import random_batch_arrays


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
