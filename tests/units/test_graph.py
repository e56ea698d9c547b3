"""Graph contract: placeholders, scopes, the masked loss and its gradient."""
import numpy as np
import pytest

from agents.trainer import Trainer
from blocs.tf1 import tf
from tests.batches import random_batch_arrays


@pytest.fixture
def agent(small_config):
    with Trainer(small_config) as trainer:
        agent = trainer.agent
        yield agent


def test_placeholders_names_shapes_dtypes(agent):
    g = agent.graph
    expected = {"inputs/obs": (tf.float32, [None, None, 4]), "inputs/act": (tf.int32, [None, None]),
                "inputs/q_values": (tf.float32, [None, None]), "inputs/mask": (tf.float32, [None, None])}
    for name, (dtype, shape) in expected.items():
        tensor = g.get_tensor_by_name(name + ":0")
        assert tensor.op.type == "Placeholder"
        assert tensor.dtype == dtype
        assert tensor.shape.as_list() == shape
    assert agent.net.inputs.obs is g.get_tensor_by_name("inputs/obs:0")


def test_scopes_exist_in_build_order(agent):
    names = [op.name for op in agent.graph.get_operations()]
    first = {}
    for i, name in enumerate(names):
        first.setdefault(name.split("/")[0], i)
    order = ["inputs", "policy", "sample_action", "loss", "optimizer", "summaries"]
    assert all(scope in first for scope in order), sorted(first)
    assert [first[s] for s in order] == sorted(first[s] for s in order)
    assert "sample_action_1" not in first  # acting's two tensors share one scope
    assert {"sample_action/action", "sample_action/mode"} <= set(names)
    variables = [v.op.name for v in agent.net.policy.variables]
    assert variables == ["policy/dense_0/kernel", "policy/dense_0/bias", "policy/out/kernel", "policy/out/bias"]
    assert not any(op.name.startswith("Placeholder") for op in agent.graph.get_operations())


def loss_and_grads(agent, obs, act, w, mask):
    inputs = agent.net.inputs
    with agent.graph.as_default():
        grads = tf.gradients(agent.net.loss.total, agent.net.policy.variables)
    feed = {inputs.obs: obs, inputs.act: act, inputs.q_values: w, inputs.mask: mask}
    return agent.session.run([agent.net.loss.total, grads, agent.net.policy.logits], feed)


def test_loss_matches_the_formula_by_hand(agent):
    rng = np.random.default_rng(0)
    obs, act, w, mask = random_batch_arrays(rng, [5, 2, 3], 5)
    loss, _, logits = loss_and_grads(agent, obs, act, w, mask)
    logp_all = logits - np.log(np.exp(logits).sum(-1, keepdims=True))
    logp = np.take_along_axis(logp_all, act[..., None], -1)[..., 0]
    expected = -(mask * logp * w).sum() / mask.sum()
    assert loss == pytest.approx(expected, rel=1e-5)


def test_padding_does_not_change_loss_or_gradient(agent):
    rng = np.random.default_rng(1)
    obs, act, w, mask = random_batch_arrays(rng, [6, 1, 4], 6)
    loss, grads, _ = loss_and_grads(agent, obs, act, w, mask)
    pad = mask == 0
    obs2, act2, w2 = obs.copy(), act.copy(), w.copy()
    obs2[pad] = 1e3 * rng.normal(size=obs2[pad].shape)
    act2[pad] = 1 - act2[pad]
    w2[pad] = 1e6
    loss2, grads2, _ = loss_and_grads(agent, obs2, act2, w2, mask)
    assert loss2 == loss
    for g1, g2 in zip(grads, grads2):
        np.testing.assert_array_equal(g1, g2)


def test_gradient_wrt_logits_is_the_score_function(agent):
    """d(-w log softmax(z)_a)/dz = -w (onehot(a) - p) / steps, the log-derivative trick by hand.

    The loss runs the network on the real steps only; its logits are the acting logits at those steps.
    """
    rng = np.random.default_rng(2)
    obs, act, w, mask = random_batch_arrays(rng, [3, 2], 3)
    with agent.graph.as_default():
        dlogits = tf.gradients(agent.net.loss.total, agent.net.policy.layers[-1].preactivation)[0]
    inputs = agent.net.inputs
    feed = {inputs.obs: obs, inputs.act: act, inputs.q_values: w, inputs.mask: mask}
    policy = agent.net.policy
    got, learning, logits = agent.session.run([dlogits, policy.layers[-1].preactivation, policy.logits], feed)
    real = mask > 0
    assert got.shape == (real.sum(), 2)
    np.testing.assert_allclose(learning, logits[real], rtol=1e-6)
    p = np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)
    onehot = np.eye(2)[act]
    expected = -(mask * w)[..., None] * (onehot - p) / mask.sum()
    np.testing.assert_allclose(got, expected[real], rtol=1e-5, atol=1e-7)


def test_weights_get_no_gradient(agent):
    with agent.graph.as_default():
        assert tf.gradients(agent.net.loss.total, agent.net.inputs.q_values)[0] is None


def test_check_numerics_stops_a_nan_loss(agent):
    rng = np.random.default_rng(3)
    obs, act, w, mask = random_batch_arrays(rng, [2], 2)
    w[0, 0] = np.nan
    inputs = agent.net.inputs
    with pytest.raises(tf.errors.InvalidArgumentError, match="pseudo_loss"):
        agent.session.run(agent.net.loss.total, {inputs.obs: obs, inputs.act: act, inputs.q_values: w,
                                             inputs.mask: mask})


def test_sampling_follows_the_policy_and_the_seed(agent):
    obs = np.zeros((20000, 4), np.float32)
    probs = agent.action_probabilities(obs[:1])[0]
    actions = agent.act(obs)
    assert set(np.unique(actions)) <= {0, 1}
    assert actions.mean() == pytest.approx(probs[1], abs=0.02)
    # Stateless sampling: the counter fed with each call decides the draw.
    again = agent.act(obs)
    assert not np.array_equal(actions, again)


def test_act_deterministic_is_the_mode(agent):
    obs = np.random.default_rng(4).normal(size=(50, 4)).astype(np.float32)
    np.testing.assert_array_equal(agent.act_deterministic(obs), agent.action_probabilities(obs).argmax(1))


def test_the_entropy_bonus_is_subtracted_from_the_loss_and_absent_at_zero():
    """total = pseudo_loss - coef * mean entropy over the real steps; at coef 0 the graph is the plain one."""
    import numpy as np

    from blocs.loss import pseudo_loss
    from blocs.tf1 import tf, tf1

    logp = np.array([[-0.5, -1.0], [-2.0, -3.0]], np.float32)
    q = np.array([[2.0, 1.0], [4.0, 0.0]], np.float32)
    mask = np.array([[1.0, 1.0], [1.0, 0.0]], np.float32)
    entropy = np.array([[0.6, 0.4], [0.2, 9.0]], np.float32)  # 9 on the padding: never counted
    for coef in (0.0, 0.5):
        graph = tf.Graph()
        with graph.as_default(), tf1.Session() as session:
            terms = pseudo_loss(tf.constant(logp), tf.constant(q), tf.constant(mask), tf.constant(entropy),
                                entropy_coef=coef)
            total, plain, mean_entropy = session.run([terms.total, terms.pseudo_loss, terms.entropy])
            kinds = {op.type for op in graph.get_operations() if op.name.startswith("loss/total")}
        # by hand: pseudo-loss -(0.5*2 + 1*1 + 2*4) / 3 = 10/3; mean entropy (0.6 + 0.4 + 0.2) / 3 = 0.4
        assert np.isclose(plain, 10 / 3) and np.isclose(mean_entropy, 0.4)
        assert np.isclose(total, 10 / 3 - coef * 0.4)
        assert kinds == ({"Identity"} if coef == 0 else {"Sub"})
