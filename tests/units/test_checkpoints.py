"""Checkpoints, exact resume and the NaN/Inf guard, in-process."""
import json
import os

import gymnasium as gym
import numpy as np
import pytest

import tests.envs  # noqa: F401  (registers the purpose-built envs)
from agents.trainer import Trainer
from agents.checkpoint_store import Checkpoints
from blocs.config import Config
from blocs.errors import CheckpointError, NumericsError
from blocs.tf1 import tf1
from experiments import runs
from experiments.runs.run_checkpoints import of_run

TIMING = ("seconds", "time_sampling", "time_weights", "time_update")
OBS = np.random.default_rng(0).normal(size=(16, 4)).astype(np.float32)


def numbers(rows):
    """The rows without their timings, NaN (a column with no value yet) spelled so that it equals itself."""
    return [{k: "nan" if v != v else v for k, v in row.items() if k not in TIMING} for row in rows]


def test_config_json_rebuilds_the_same_graph(tmp_path, small_config):
    config = small_config.replace(hidden_sizes=(8, 6), activation="relu", checkpoint_every=3)
    runs.write_config(str(tmp_path), config)
    again = runs.read_config(str(tmp_path))
    assert again == config
    with Trainer(config) as ta, Trainer(again) as tb:
        a, b = ta.agent, tb.agent
        assert a.graph.as_graph_def() == b.graph.as_graph_def()
        assert [(v.op.name, v.shape.as_list()) for v in a.saved_variables] == \
            [(v.op.name, v.shape.as_list()) for v in b.saved_variables]
        # Same graph seed too: the same initial parameters.
        np.testing.assert_array_equal(a.action_probabilities(OBS), b.action_probabilities(OBS))


def test_last_every_k_best_by_return_and_a_bounded_number_kept(tmp_path, small_config):
    config = small_config.replace(epochs=5, checkpoint_every=2, keep_checkpoints=2)
    folder = str(tmp_path / "checkpoints")
    checkpoints = of_run(str(tmp_path), config)
    with Trainer(config) as trainer:
        rows = trainer.train(checkpoints=checkpoints)
    last = checkpoints.latest("last")
    assert (last.epochs_done, last.env_steps) == (5, rows[-1]["env_steps"])
    # last saved after epochs 2, 4 and 5 (the final one); the oldest is deleted.
    assert sorted(n for n in os.listdir(folder) if n.startswith("last-") and n.endswith(".index")) == \
        ["last-4.index", "last-5.index"]
    returns = [row["return_mean"] for row in rows]
    best = checkpoints.latest("best")
    assert best.return_mean == max(returns)
    assert best.epochs_done == returns.index(max(returns))  # the parameters that sampled that batch
    improving = [e for e in range(5) if returns[e] > max(returns[:e], default=-np.inf)]
    kept = sorted(n for n in os.listdir(folder) if n.startswith("best-") and n.endswith(".index"))
    assert kept == sorted(f"best-{e}.index" for e in improving[-2:])
    assert json.loads(open(os.path.join(folder, "best.json")).read())["kept"] == \
        [f"best-{e}" for e in improving[-2:]]


def test_best_holds_the_parameters_that_sampled_the_best_batch(tmp_path, small_config):
    config = small_config.replace(epochs=1)
    checkpoints = Checkpoints(str(tmp_path))
    with Trainer(config) as trainer:
        agent = trainer.agent
        before = agent.action_probabilities(OBS)
        trainer.train(checkpoints=checkpoints)
        after = agent.action_probabilities(OBS)
    with Trainer(config.replace(seed=3)) as fresh_trainer:
        fresh = fresh_trainer.agent
        fresh.restore(checkpoints.latest("best").prefix)
        np.testing.assert_array_equal(fresh.action_probabilities(OBS), before)
        fresh.restore(checkpoints.latest("last").prefix)
        np.testing.assert_array_equal(fresh.action_probabilities(OBS), after)


def stop_after(rows_wanted=None, act_calls=None):
    """A should_stop that turns True after ``rows_wanted`` epochs, or after ``act_calls`` polls (mid-epoch)."""
    state = {"polls": 0, "rows": 0}

    def count_rows(row, summaries):
        state["rows"] += 1

    def should_stop():
        state["polls"] += 1
        if act_calls is not None:
            return state["polls"] > act_calls
        return state["rows"] >= rows_wanted

    return should_stop, count_rows


@pytest.mark.parametrize("where, changes", [
    ("between epochs", {}),
    ("mid-collection", {}),
    # A sync vector env (one generator per sub-env) instead of CartPole's own vector env.
    ("mid-collection", {"env_id": "tests.envs:Counter-v0"}),
    # Variables beyond the policy's: the value net with its optimizer, the observation normaliser.
    ("mid-collection", {"baseline": "value", "normalize_obs": True}),
])
def test_resume_gives_the_numbers_of_an_uninterrupted_run(tmp_path, small_config, where, changes):
    config = small_config.replace(epochs=5, checkpoint_every=1, **changes)
    with Trainer(config) as trainer:
        straight = trainer.train()
    folder = str(tmp_path / "checkpoints")
    checkpoints = Checkpoints(folder)
    with Trainer(config) as trainer:
        if where == "between epochs":
            should_stop, count = stop_after(rows_wanted=2)
        else:  # stops inside epoch 2's collection: that epoch is dropped
            should_stop, count = stop_after(act_calls=2 * 200 + 30)
        first = trainer.train(callbacks=[count], checkpoints=checkpoints, should_stop=should_stop)
        checkpoints.save_last_if_behind(trainer)
    assert 1 <= len(first) < 5
    assert checkpoints.latest("last").epochs_done == len(first)
    with Trainer(config.replace(seed=config.seed)) as resumed_trainer:
        Checkpoints(folder).resume(resumed_trainer)
        assert resumed_trainer.epoch == len(first)
        rest = resumed_trainer.train()
    assert numbers(first + rest) == numbers(straight)


def test_absurd_learning_rate_stops_with_the_epoch_and_tensor(tmp_path, small_config):
    config = small_config.replace(epochs=6, lr=1e38)
    checkpoints = Checkpoints(str(tmp_path))
    with Trainer(config) as trainer:
        with pytest.raises(NumericsError) as info:
            trainer.train(checkpoints=checkpoints)
        stopped_at = trainer.epoch
    assert info.value.epoch == stopped_at >= 1
    assert "policy/logits" in str(info.value) and f"epoch {stopped_at}" in str(info.value)
    last = checkpoints.latest("last")
    assert last.epochs_done == stopped_at  # the last completed epoch, untouched by the failed one
    reader = tf1.train.load_checkpoint(last.prefix)
    values = [reader.get_tensor(name) for name in reader.get_variable_to_shape_map()]
    assert values and all(np.all(np.isfinite(v)) for v in values)  # finite parameters (if absurdly large)


def nan_env(n=4, env_id="NanReward-v0"):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="sync")


def nan_config(env_id="NanReward-v0", **changes):
    return Config(name="nan", env_id=f"tests.envs:{env_id}", epochs=6, batch_size=20, num_envs=4,
                  hidden_sizes=(8,), **changes)


def test_nan_rewards_stop_before_the_update_naming_the_env(tmp_path):
    from blocs.errors import UserCodeError

    checkpoints = Checkpoints(str(tmp_path))
    with Trainer(nan_config(), env=nan_env()) as trainer:
        agent = trainer.agent
        with pytest.raises(UserCodeError) as info:  # the env's broken promise, not a NaN of the numbers
            trainer.train(checkpoints=checkpoints)
        stopped_at = trainer.epoch
        kept = agent.action_probabilities(np.ones((3, 2), np.float32))
    assert stopped_at >= 1
    assert str(info.value).startswith("env 'NanReward-v0': step() returned NaN or Inf in ")
    last = checkpoints.latest("last")
    assert last.epochs_done == stopped_at
    with Trainer(nan_config(), env=nan_env()) as fresh_trainer:
        fresh = fresh_trainer.agent
        fresh.restore(last.prefix)  # the collection refused the batch: the checkpoint is the live model
        np.testing.assert_array_equal(fresh.action_probabilities(np.ones((3, 2), np.float32)), kept)


def test_weights_that_overflow_stop_before_the_update(tmp_path):
    """Rewards of 1e39 are finite, but their weights overflow float32: a NaN/Inf stop naming the weights,
    before any variable changes."""
    checkpoints = Checkpoints(str(tmp_path))
    with Trainer(nan_config("HugeReward-v0"), env=nan_env(env_id="HugeReward-v0")) as trainer:
        agent = trainer.agent
        with np.errstate(over="ignore"), pytest.raises(NumericsError) as info:
            trainer.train(checkpoints=checkpoints)
        kept = agent.action_probabilities(np.ones((3, 2), np.float32))
    assert (info.value.epoch, info.value.tensor) == (0, "weights")
    assert "Inf" in str(info.value)
    last = checkpoints.latest("last")
    assert last is None or last.epochs_done == info.value.epoch
    with Trainer(nan_config("HugeReward-v0"), env=nan_env(env_id="HugeReward-v0")) as fresh_trainer:
        fresh = fresh_trainer.agent  # the same seed: the same initial parameters, which the failed epoch kept
        np.testing.assert_array_equal(fresh.action_probabilities(np.ones((3, 2), np.float32)), kept)


def test_without_graph_checks_the_python_side_still_stops(tmp_path):
    # From the env's 41st step on, after epoch 0 (whose histograms would refuse the Inf first: the next test).
    config = nan_config("HugeRewardLater-v0", check_numerics=False).replace(epochs=20)
    with Trainer(config, env=nan_env(env_id="HugeRewardLater-v0")) as trainer:
        with np.errstate(over="ignore", invalid="ignore"), pytest.raises(NumericsError, match="check_numerics on"):
            trainer.train()
    assert 1 <= trainer.epoch < 10


def test_without_graph_checks_a_histogram_that_refuses_an_inf_is_a_numerics_stop_naming_it():
    config = nan_config("HugeReward-v0", check_numerics=False)
    with Trainer(config, env=nan_env(env_id="HugeReward-v0")) as trainer:
        with np.errstate(over="ignore", invalid="ignore"), pytest.raises(NumericsError) as info:
            trainer.train()
    assert (info.value.epoch, info.value.tensor) == (0, "summaries/weights_q_values (Inf)")


def test_a_gradient_norm_that_overflows_with_the_checks_on_says_so():
    """Rewards of 1e20: the weights, the loss and every gradient are finite, but the gradients' norm is not.
    The graph checks ran, so the message does not tell to turn them on."""
    with Trainer(nan_config("LargeReward-v0"), env=nan_env(env_id="LargeReward-v0")) as trainer:
        with pytest.raises(NumericsError) as info:
            trainer.train()
    assert info.value.tensor == "optimizer/grad_norm"
    assert str(info.value) == ("epoch 0: NaN or Inf in optimizer/grad_norm (found after the update: the gradients "
                               "were finite, their norm overflowed)")


def test_restore_refuses_a_checkpoint_of_another_shape(tmp_path, small_config):
    with Trainer(small_config) as trainer:
        agent = trainer.agent
        path = agent.save(str(tmp_path / "ck"))
    with Trainer(small_config.replace(hidden_sizes=(5,))) as other_trainer:
        other = other_trainer.agent
        with pytest.raises(CheckpointError, match=r"policy/dense_0/kernel has shape \[4, 8\] there but the "
                                                  r"config builds \[4, 5\]"):
            other.restore(path)
        with pytest.raises(CheckpointError, match="no checkpoint at"):
            other.restore(str(tmp_path / "missing"))


def test_numerics_messages_name_the_tensor():
    from blocs.errors import numerics_tensor
    assert numerics_tensor("x\nNaN/Inf guard on loss/pseudo_loss : Tensor had NaN values\n") == \
        "loss/pseudo_loss (NaN)"
    assert numerics_tensor("detected in gradient. b'NaN/Inf guard on policy/logits' : Tensor had Inf values") == \
        "gradient/policy/logits (Inf)"
    assert numerics_tensor("Assign requires shapes of both tensors to match") is None
