"""A NaN or an Inf is named by where it came from: the env (its observations, its rewards), a user's baseline
(its weights), the config (``--log-std-init``, see test_config_flags), or the numbers themselves, whose hint
is chosen from the tensor that went non-finite."""
import pytest

from blocs.errors import numerics_hint
from tests.helpers import run_cli

SMALL = ("--batch-size", "50", "--num-envs", "2", "--hidden", "8")


def error_line(result):
    (line,) = [ln for ln in result.stderr.splitlines() if ln.startswith("python -m experiments.train:")]
    assert "Traceback" not in result.stderr
    return line


@pytest.mark.parametrize("env_id, flags", [
    ("NanObservation-v0", ()),  # the policy's check on its logits fails first: the env is named all the same
    ("NanObservation-v0", ("--no-checks",)),
    ("NanReward-v0", ()),
    ("NanReward-v0", ("--no-checks",)),  # the collector checks whatever the flag
])
def test_nan_from_the_env_is_named_as_the_env_s_broken_promise(tmp_path, env_id, flags):
    import re

    result = run_cli("experiments.train", "--env", f"tests.envs:{env_id}", "--epochs", "20", *SMALL, *flags,
                     "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 3, result.stderr
    line = error_line(result)
    what = "observation" if "Observation" in env_id else "reward"
    assert re.match(rf"python -m experiments\.train: error: env '{env_id}': (reset\(\) and )?step\(\) returned NaN "
                    rf"or Inf in \d+ {what}\(s\)( of the batch)?; an env must return finite observations and "
                    rf"rewards; training stopped, \d+ completed epoch\(s\) are saved in ", line), line
    assert "lower --lr" not in line


@pytest.mark.parametrize("factory, message", [
    ("nan_on_padding", "weights() returned "),
    ("padding_not_zero", "weights() returned "),
])
def test_a_baseline_whose_weights_break_the_padding_is_named(tmp_path, factory, message):
    result = run_cli("experiments.train", "--epochs", "2", *SMALL, "--baseline", f"tests.user_baselines:{factory}",
                     "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 3, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"python -m experiments.train: error: baseline 'tests.user_baselines:{factory}': "
                           f"{message}"), line
    assert " non-zero (or NaN) weight(s) on the padding, where batch.mask is 0; a baseline must keep the padding 0 " \
           "(multiply what it subtracts by batch.mask); training stopped, " in line


def test_weights_that_overflow_get_the_hint_of_the_weights(tmp_path):
    result = run_cli("experiments.train", "--env", "tests.envs:HugeReward-v0", "--epochs", "2", *SMALL,
                     "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 3, result.stderr
    line = error_line(result)  # numpy's own warning on the overflowing cast may come before it
    assert "error: epoch 0: NaN or Inf in weights (" in line
    assert line.endswith("; the weights (the reward-to-go minus the baseline) overflow float32: scale the env's "
                         "rewards down"), line


@pytest.mark.parametrize("tensor, hint", [
    ("policy/logits (Inf)", "the policy's outputs overflowed: lower --lr, or pass --normalize-obs"),
    ("policy/mean (NaN)", "the policy's outputs overflowed: lower --lr"),
    ("policy/sampled actions", "the policy's outputs (the logits, or a Gaussian policy's mean and std) overflowed"),
    ("gradient/policy/log_std (NaN)", "the Gaussian policy's std went to 0 or past float32 (its log std): lower "
                                      "--lr, or start --log-std-init nearer 0"),
    ("gradient/policy/dense_0/kernel (NaN)", "lower --lr, or scale the env's rewards down"),
    ("optimizer/grad_norm", "lower --lr, or scale the env's rewards down"),
    ("loss/pseudo_loss (Inf)", "scale the env's rewards down, or lower --lr"),
    ("loss/pseudo_loss or its gradient", "scale the env's rewards down, or lower --lr"),
    ("weights", "the weights (the reward-to-go minus the baseline) overflow float32"),
    ("summaries/weights_q_values (Inf)", "the weights (the reward-to-go minus the baseline) overflow float32"),
    ("batch.obs", "check the env's observations"),
    ("batch.rew", "check the env's rewards"),
])
def test_the_hint_is_chosen_from_the_tensor(tensor, hint):
    assert numerics_hint(tensor).startswith(hint)


def test_the_tensor_a_histogram_refused_is_named():
    from blocs.errors import numerics_tensor

    assert numerics_tensor("Infinity in Histogram for: summaries/weights_q_values\n\t [[{{node x}}]]") == \
        "summaries/weights_q_values (Inf)"
    assert numerics_tensor("Nan in summary histogram for: summaries/policy/out/kernel") == \
        "summaries/policy/out/kernel (NaN)"
