"""The assertions between blocs: each one fires with a message saying what was expected and what came, and
switching them off (config, ``--no-checks``, environment variable) removes the calls altogether."""
import dataclasses
import json

import numpy as np
import pytest

from blocs import checks
from blocs.batch import pad_trajectories
from blocs.checks import CheckError
from experiments.runs import CONFIG_FILE
from tests.helpers import run_cli


def make_batch():
    trajectories = [(np.ones((3, 2), np.float32), np.array([0, 1, 0], np.int32), np.array([1.0, 1.0, 1.0]),
                     True, False),
                    (np.ones((1, 2), np.float32), np.array([1], np.int32), np.array([2.0]), False, True)]
    return pad_trajectories(trajectories, obs_dim=2)


def test_a_good_batch_passes_every_check():
    batch = make_batch()
    checks.padded_batch(batch)
    batch.check()
    checks.weights(np.array([[3.0, 2.0, 1.0], [2.0, 0.0, 0.0]]), batch.mask)


@pytest.mark.parametrize("change, message", [
    (dict(act=np.zeros((2, 3), np.int64)), "batch.act: expected dtype int32, got dtype int64"),
    (dict(obs=np.zeros((2, 4, 2), np.float32)), "batch.obs: expected shape [2, 3, *], got shape [2, 4, 2]"),
    (dict(mask=np.array([[1, 1, 1], [1, 1, 0]], np.float32)),
     "batch.mask: expected lengths[1] = 1 ones in row 1, got 2"),
    (dict(mask=np.array([[1, 0, 1], [1, 0, 0]], np.float32), lengths=np.array([2, 1])),
     "batch.mask: expected ones then zeros in each row (real steps first, padding after), got row 0 = [1, 0, 1]"),
    (dict(mask=np.array([[1, 1, 0.5], [1, 0, 0]], np.float32)), "batch.mask: expected only 0 and 1, got values"),
    (dict(rew=np.array([[1.0, 1.0, 1.0], [2.0, 0.0, 7.0]])),
     "batch.rew: expected 0 on padding (where mask is 0), got 1 non-zero padded value(s), the first 7 at index (1, 2)"),
    (dict(rew=np.array([[1.0, np.nan, 1.0], [2.0, 0.0, 0.0]])),
     "batch.rew: expected finite values, got 1 NaN/Inf value(s), the first at index (0, 1)"),
    (dict(returns=np.array([3.0, 5.0])), "batch.returns: expected the sum of each row of rew (row 1: 2), got 5"),
])
def test_each_batch_check_fires_with_its_message(change, message):
    batch = dataclasses.replace(make_batch(), **change)
    with pytest.raises(CheckError) as info:
        checks.padded_batch(batch)
    assert message in str(info.value)


def test_weights_checks_say_what_came():
    mask = make_batch().mask
    with pytest.raises(CheckError, match=r"weights: expected shape \[2, 3\], got shape \[2, 4\]"):
        checks.weights(np.zeros((2, 4)), mask)
    with pytest.raises(CheckError, match="weights: expected a floating dtype, got dtype int64"):
        checks.weights(np.zeros((2, 3), np.int64), mask)
    with pytest.raises(CheckError, match=r"weights: expected 0 on padding .* the first 4 at index \(1, 1\)"):
        checks.weights(np.array([[1.0, 1.0, 1.0], [1.0, 4.0, 0.0]]), mask)
    with pytest.raises(CheckError, match="weights: expected finite values, got 1 NaN/Inf"):
        checks.weights(np.array([[1.0, np.inf, 1.0], [1.0, 0.0, 0.0]]), mask)


def test_trajectory_and_attribute_checks():
    good = (np.zeros((2, 4), np.float32), np.array([0, 1]), np.array([1.0, 1.0]), True, False)
    checks.trajectories([good], obs_dim=4)
    with pytest.raises(CheckError, match=r"collect\(\)\[0\].obs: expected shape \[L, 4\], got shape \[2, 3\]"):
        checks.trajectories([(np.zeros((2, 3)),) + good[1:]], obs_dim=4, where="collect()")
    with pytest.raises(CheckError, match=r"trajectories\[1\]: expected act and rew of shape \[2\] like obs"):
        checks.trajectories([good, good[:1] + (np.array([0]),) + good[2:]], obs_dim=4)
    with pytest.raises(CheckError, match="trajectories: expected at least one trajectory, got an empty list"):
        checks.trajectories([], obs_dim=4)
    expected = "trajectories\\[0\\]: expected a sequence of 5 items .*, got list of length 2"
    with pytest.raises(CheckError, match=expected):
        checks.trajectories([[1, 2]], obs_dim=4)
    with pytest.raises(CheckError, match="collector: expected a method collect\\(\\), got object without"):
        checks.attributes("collector", object(), (), ("collect",))
    with pytest.raises(CheckError, match="policy: expected an object with attribute\\(s\\) logp, action, got "
                                         "tuple without logp, action"):
        checks.attributes("policy", (), ("logp", "action"))


def test_tensor_checks_on_graph_tensors():
    from blocs.tf1 import tf, tf1
    with tf.Graph().as_default():
        x = tf1.placeholder(tf.float32, [None, None, 4])
        checks.tensor("x", x, shape=(None, None, 4), dtype=tf.float32)
        with pytest.raises(CheckError, match=r"x: expected shape \[\*, \*, 3\], got \(None, None, 4\) \(axis 2\)"):
            checks.tensor("x", x, shape=(None, None, 3))
        with pytest.raises(CheckError, match="x: expected a tensor of rank 0"):
            checks.tensor("x", x, shape=())
        with pytest.raises(CheckError, match="x: expected dtype int32, got dtype float32"):
            checks.tensor("x", x, dtype=tf.int32)
        with pytest.raises(CheckError, match="x: expected a graph tensor, got ndarray"):
            checks.tensor("x", np.zeros(3))


def test_the_environment_variable_turns_checks_off(monkeypatch):
    monkeypatch.delenv(checks.ENV_VAR, raising=False)
    assert checks.active() and checks.active(True) and not checks.active(False)
    for off in ("0", "off", "False", " no "):
        monkeypatch.setenv(checks.ENV_VAR, off)
        assert not checks.active(True)
    monkeypatch.setenv(checks.ENV_VAR, "1")
    assert checks.active(True)


@pytest.fixture
def tripwires(monkeypatch):
    """Every check raises when called, so a run proves whether the checks were called at all."""
    calls = []

    def tripwire(name):
        def fire(*args, **kwargs):
            calls.append(name)
            raise CheckError(name, "not to be called", "a call")
        return fire

    for name in ("padded_batch", "weights", "mask", "array", "finite", "zero_on_padding"):
        monkeypatch.setattr(checks, name, tripwire(name))
    return calls


def test_checks_off_means_the_agent_calls_none_of_them(small_config, tripwires, monkeypatch):
    from agents.trainer import Trainer
    monkeypatch.delenv(checks.ENV_VAR, raising=False)
    with Trainer(small_config.replace(check_numerics=False, epochs=2)) as trainer:
        agent = trainer.agent
        assert not agent.checks
        assert not [op for op in agent.graph.get_operations() if op.type == "CheckNumerics"]
        trainer.train()
    assert tripwires == []


def test_checks_on_are_called_at_every_update(small_config, tripwires, monkeypatch):
    from agents.trainer import Trainer
    monkeypatch.delenv(checks.ENV_VAR, raising=False)
    with Trainer(small_config) as trainer:
        agent = trainer.agent
        assert agent.checks
        assert [op for op in agent.graph.get_operations() if op.type == "CheckNumerics"]
        with pytest.raises(CheckError, match="padded_batch: expected not to be called"):
            trainer.train()
    assert tripwires == ["padded_batch"]


def test_the_environment_variable_wins_over_the_config(small_config, tripwires, monkeypatch):
    from agents.trainer import Trainer
    monkeypatch.setenv(checks.ENV_VAR, "0")
    with Trainer(small_config.replace(epochs=1)) as trainer:
        agent = trainer.agent
        assert not agent.checks
        assert not trainer.config.check_numerics  # what ran, as config.json will record it
        trainer.train()
    assert tripwires == []


def test_the_agent_stops_on_a_broken_batch_with_the_message(small_config):
    from agents.trainer import Trainer
    with Trainer(small_config) as trainer:
        agent = trainer.agent
        batch = trainer.collector.collect(agent.act, 50)
        bad = dataclasses.replace(batch, act=batch.act.astype(np.int64))
        with pytest.raises(CheckError, match="batch.act: expected dtype int32, got dtype int64"):
            agent.update(bad)


SHORT = ("--epochs", "1", "--batch-size", "50", "--num-envs", "2")


@pytest.mark.parametrize("how", ["flag", "env"])
def test_train_command_turns_checks_off_by_flag_or_environment(tmp_path, how, monkeypatch):
    # The variable is read when the agent is built, not at import: setting it in this process is enough.
    monkeypatch.delenv(checks.ENV_VAR, raising=False)
    args = list(SHORT) + ["--logdir", str(tmp_path), "--run-name", "r"]
    if how == "flag":
        args.append("--no-checks")
    else:
        monkeypatch.setenv(checks.ENV_VAR, "0")
    result = run_cli("experiments.train", *args)
    assert result.returncode == 0, result.stderr
    config = json.loads((tmp_path / "essay-cartpole" / "r" / CONFIG_FILE).read_text())
    assert config["check_numerics"] is False
