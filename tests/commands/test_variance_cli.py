"""``python -m experiments.variance`` as a user runs it, and the estimator flags of ``experiments.train``."""
import csv
import json
import os

import numpy as np
import pytest

from blocs.config import Config
from experiments.runs import CONFIG_FILE
from experiments.variance_lab.estimators import DEFAULT_ESTIMATORS, parse_estimators
from experiments.variance_lab.statistics import bias_statistics, variance_statistics
from tests.helpers import assert_run_failed, assert_usage_error, run_cli, run_module

SHORT = ("--train-epochs", "0,1", "--batches", "4", "--batch-size", "200", "--num-envs", "4", "--value-warmup", "1")


def test_short_lab_run_writes_every_file(tmp_path):
    out = tmp_path / "lab"
    result = run_cli("experiments.variance", *SHORT, "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    names = [e.name for e in parse_estimators(DEFAULT_ESTIMATORS)]
    with open(out / "variance.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(int(r["train_epochs"]), r["estimator"]) for r in rows] == [(k, n) for k in (0, 1) for n in names]
    assert all(float(r["variance_ratio"]) > 0 for r in rows)
    data = json.loads((out / "variance.json").read_text())
    assert data["train_epochs"] == [0, 1] and data["batches"] == 4 and len(data["rows"]) == len(rows)
    assert (out / "variance.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for name in names:  # one TensorBoard run per estimator
        assert any(f.startswith("events.out.tfevents") for f in os.listdir(out / name)), name
    lines = result.stdout.splitlines()
    header = next(line for line in lines if line.startswith("estimator"))
    assert "var/full" in header and "shift" in header and "moved" in header
    assert sum(line.startswith("full ") for line in lines) == 2  # one table per K
    # Each K's table is printed as soon as it is measured, before training to the next K.
    position = {prefix: next(i for i, line in enumerate(lines) if line.startswith(prefix))
                for prefix in ("K = 0:", "trained to epoch 1", "K = 1:")}
    assert position["K = 0:"] < position["trained to epoch 1"] < position["K = 1:"]
    assert "fewer than 30 batches" in result.stdout


@pytest.mark.parametrize("args, message", [
    (("--estimators", "rtg+bogus"), "unknown estimator 'rtg+bogus'"),
    (("--estimators", "reward-to-go"), "unknown estimator 'reward-to-go'"),
    (("--estimators", "full,rtg+"), "unknown estimator 'rtg+'"),
    (("--estimators", ","), "--estimators is empty"),
    (("--train-epochs", "10,0"), "invalid --train-epochs 10,0"),
    (("--batches", "1"), "invalid --batches 1"),
    (("--epochs", "3"), "unrecognized arguments: --epochs 3"),
    (("--baseline", "optimal", "--normalize-advantages"), "invalid normalize_advantages=True"),
    (("--env", "CartPole-v9"), "unknown env id 'CartPole-v9'"),
])
def test_lab_bad_input_is_one_line_exit_2_nothing_written(tmp_path, args, message):
    out = tmp_path / "lab"
    result = run_cli("experiments.variance", *SHORT, *args, "--out", str(out))
    assert_usage_error(result, message)
    assert not out.exists()


def test_lab_refuses_to_overwrite_results(tmp_path):
    out = tmp_path / "lab"
    out.mkdir()
    (out / "variance.csv").write_text("keep me")
    result = run_module("experiments.variance", *SHORT, "--out", str(out))
    assert result.returncode == 2 and "already holds variance.csv" in result.stderr
    assert (out / "variance.csv").read_text() == "keep me" and os.listdir(out) == ["variance.csv"]


def test_estimator_flags_reach_config_json(tmp_path):
    result = run_cli("experiments.train", "--epochs", "2", "--batch-size", "200", "--num-envs", "4",
                     "--baseline", "value", "--normalize-advantages", "--value-hidden", "16,16", "--value-lr",
                     "0.003", "--value-iters", "7", "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 0, result.stderr
    config = Config.from_json((tmp_path / "essay-cartpole" / "r" / CONFIG_FILE).read_text())
    assert (config.baseline, config.normalize_advantages, config.value_hidden_sizes, config.value_lr,
            config.value_iters) == ("value", True, (16, 16), 0.003, 7)
    result = run_cli("experiments.train", "--config", "cartpole-full-optimal", "--epochs", "1", "--batch-size",
                     "200", "--num-envs", "4", "--leave-one-out", "--logdir", str(tmp_path), "--run-name", "o")
    assert result.returncode == 0, result.stderr
    config = Config.from_json((tmp_path / "cartpole-full-optimal" / "o" / CONFIG_FILE).read_text())
    assert (config.baseline, config.reward_to_go, config.baseline_leave_one_out) == ("optimal", False, True)


@pytest.mark.parametrize("args, message", [
    (("--baseline", "median"), "invalid baseline='median': must be one of none, mean"),
    (("--leave-one-out",), "invalid baseline_leave_one_out=True: must be False unless baseline is mean or optimal"),
    (("--baseline", "value", "--value-lr", "0"), "invalid value_lr=0.0: must be > 0"),
    (("--baseline", "value", "--value-iters", "0"), "invalid value_iters=0: must be >= 1"),
    (("--value-hidden", ""), "invalid value_hidden_sizes=(): must be at least one layer"),
])
def test_train_estimator_flags_bad_input(tmp_path, args, message):
    result = run_cli("experiments.train", "--epochs", "1", *args, "--logdir", str(tmp_path / "logs"))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert not (tmp_path / "logs").exists()


def test_statistics_by_hand():
    rng = np.random.default_rng(0)
    base = rng.normal(size=(400, 3)) + np.array([1.0, 2.0, 0.0])
    samples = {"full": base, "half": 0.5 * base + 0.5 * np.array([1.0, 2.0, 0.0]), "same": base.copy(),
               "shrunk": base - 0.2 * np.array([1.0, 2.0, 0.0])}
    var = variance_statistics(samples)
    assert var["full"]["variance_ratio"] == 1.0 and var["same"]["variance_ratio"] == 1.0
    assert var["half"]["variance_ratio"] == pytest.approx(0.25)  # half the deviations, a quarter the variance
    assert var["half"]["variance_ratio_low"] <= 0.25 <= var["half"]["variance_ratio_high"]
    bias = bias_statistics(samples, "full")
    assert not bias["same"]["moved"] and np.isnan(bias["full"]["shift"])
    assert not bias["half"]["moved"]  # the mean stayed at [1, 2, 0]
    assert bias["shrunk"]["moved"] and bias["shrunk"]["shift"] == pytest.approx(-0.2, abs=0.02)


def test_parse_estimators():
    parsed = parse_estimators("rtg+value,full+optimal-loo,rtg")
    assert [e.name for e in parsed] == ["full", "rtg+value", "full+optimal-loo", "rtg"]
    assert parsed[2].baseline == "optimal" and parsed[2].leave_one_out and not parsed[2].reward_to_go
    assert parsed[1].reward_to_go and parsed[1].baseline == "value" and not parsed[1].leave_one_out


def test_the_lab_measures_a_plug_in_baseline(tmp_path):
    out = tmp_path / "lab"
    result = run_cli("experiments.variance", *SHORT, "--estimators", "rtg,rtg+tests.user_baselines:median",
                     "--out", str(out))
    assert result.returncode == 0, result.stderr
    with open(out / "variance.csv", newline="") as f:
        rows = {(r["train_epochs"], r["estimator"]): r for r in csv.DictReader(f)}
    for k in ("0", "1"):
        median = rows[(k, "rtg+tests.user_baselines:median")]
        assert median["unbiased"] in ("False", "false", "0")
        # Subtracting a constant b changes the estimate: its variance is not the plain estimator's.
        assert median["total_variance"] != rows[(k, "rtg")]["total_variance"]


def test_parse_estimators_takes_plug_ins():
    (_, plug_in) = parse_estimators("rtg+tests.user_baselines:median")
    assert plug_in == ("rtg+tests.user_baselines:median", True, "tests.user_baselines:median", False)


def test_a_user_estimator_baseline_that_breaks_its_promise_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "lab"
    result = run_cli("experiments.variance", "--train-epochs", "0", "--batches", "3", "--batch-size", "100",
                     "--num-envs", "2", "--hidden", "8", "--estimators", "full,rtg+tests.user_baselines:nan_weights",
                     "--out", str(out))
    assert_run_failed(result, "baseline 'tests.user_baselines:nan_weights': weights() returned NaN or Inf at ")
    assert "; the lab stopped, nothing was written; fix it, then run the command again" in result.stderr
    assert not out.exists()


FAILING = ("--train-epochs", "5", "--batches", "2", "--batch-size", "100", "--num-envs", "1", "--hidden", "8",
           "--estimators", "full,rtg")
"""Five epochs of training, then two measured batches: over 600 steps of the one sub-env in all."""
STOPPED = "; the lab stopped, nothing was written; "
USER_FIX = STOPPED + "fix it, then run the command again"


@pytest.mark.parametrize("args, message", [
    (("--env", "tests.envs:HugeReward-v0"),
     STOPPED + "the weights (the reward-to-go minus the baseline) overflow float32: scale the env's rewards down"),
    (("--env", "tests.envs:BrokenStepLater-v0"),
     "env 'BrokenStepLater-v0': step() raised RuntimeError: the simulator crashed" + USER_FIX),
    (("--env", "tests.envs:BrokenResetLater-v0"), "env 'BrokenResetLater-v0': reset() raised RuntimeError: reset "
                                                   "failed" + USER_FIX),
    (("--baseline", "tests.user_baselines:raising_weights"),
     "baseline 'tests.user_baselines:raising_weights': weights() raised ValueError: median of nothing" + USER_FIX),
    (("--baseline", "tests.user_baselines:short_weights"), "weights() returned shape ["),
    (("--baseline", "tests.user_baselines:nan_weights_at_5"),
     "baseline 'tests.user_baselines:nan_weights_at_5': weights() returned NaN or Inf"),
    (("--baseline", "tests.user_baselines:zeroes_batch_rewards"),
     "weights() modified the batch or an array it was given in place"),
])
def test_a_failure_during_the_lab_is_one_line_exit_3_nothing_written(tmp_path, args, message):
    out = tmp_path / "lab"
    result = run_cli("experiments.variance", *FAILING, *args, "--out", str(out))
    assert_run_failed(result, message)
    assert "the lab stopped, nothing was written" in result.stderr
    assert not out.exists()


def test_a_nan_stop_in_the_lab_names_its_epoch_and_tensor(tmp_path):
    result = run_cli("experiments.variance", *FAILING, "--env", "tests.envs:HugeReward-v0", "--out",
                     str(tmp_path / "lab"))
    assert_run_failed(result, "python -m experiments.variance: error: epoch 0: NaN or Inf in weights (")


@pytest.mark.parametrize("estimators", ["full,rtg", "rtg,rtg+optimal"])
def test_non_finite_weights_in_a_measured_batch_are_refused_not_printed_as_dashes(tmp_path, estimators):
    """No training before the measurement: the lab's own batches carry the overflow, and a statistic over
    them would be a row of '-' with exit 0."""
    out = tmp_path / "lab"
    result = run_cli("experiments.variance", "--train-epochs", "0", "--batches", "2", "--batch-size", "100",
                     "--num-envs", "1", "--hidden", "8", "--estimators", estimators, "--env",
                     "tests.envs:HugeReward-v0", "--out", str(out))
    assert_run_failed(result, "python -m experiments.variance: error: epoch 0: NaN or Inf in weights of the "
                              "estimator(s) full (Inf, in a measured batch)")
    assert STOPPED + "the weights (the reward-to-go minus the baseline) overflow float32" in result.stderr
    assert not out.exists()


def test_a_baseline_failing_before_the_lab_starts_is_exit_2(tmp_path):
    out = tmp_path / "lab"
    result = run_cli("experiments.variance", *FAILING, "--baseline", "tests.user_baselines:raising_build", "--out",
                     str(out))
    assert_usage_error(result, "baseline 'tests.user_baselines:raising_build': build() raised RuntimeError: no graph")
    assert "stopped" not in result.stderr and not out.exists()
