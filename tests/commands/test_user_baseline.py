"""A baseline defined outside the project trains through ``--baseline package.module:factory``."""
import csv
import json
import shutil

import numpy as np
import pytest

from blocs.config import Config
from blocs.errors import ConfigError, UsageError
from tests.helpers import assert_usage_error, made_once, run_cli, run_module, snapshot


def test_a_user_baseline_trains_and_reports_like_the_built_in_ones(tmp_path):
    result = run_cli("experiments.train", "--epochs", "2", "--batch-size", "200", "--num-envs", "4",
                     "--hidden", "8", "--baseline", "tests.user_baselines:median", "--logdir", str(tmp_path),
                     "--run-name", "median")
    assert result.returncode == 0, result.stderr
    run = tmp_path / "essay-cartpole" / "median"
    assert json.loads((run / "config.json").read_text())["baseline"] == "tests.user_baselines:median"
    with open(run / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["epoch"] for r in rows] == ["0", "1"]
    assert all(float(r["baseline_value"]) > 0 for r in rows)  # the median return-to-go of CartPole steps
    assert all(0 <= float(r["above_median"]) <= 1 for r in rows)
    scalars = event_scalars(run)  # TensorBoard shows the baseline's own tags like the built-in ones
    assert len(scalars["baseline/value"]) == 2 and len(scalars["baseline/above_median"]) == 2
    np.testing.assert_allclose([v for _, v in scalars["baseline/value"]],
                               [float(r["baseline_value"]) for r in rows], rtol=1e-6)


def event_scalars(run_dir) -> dict:
    """{tag: [(step, value)]} of the scalars in a run folder's event files."""
    from blocs.tf1 import tf1

    scalars: dict = {}
    for path in sorted(run_dir.glob("events.out.tfevents.*")):
        for event in tf1.train.summary_iterator(str(path)):
            for value in event.summary.value:
                if value.HasField("simple_value"):
                    scalars.setdefault(value.tag, []).append((event.step, value.simple_value))
    return scalars


def test_a_user_baseline_in_process():
    from agents.trainer import Trainer

    with Trainer(Config(epochs=1, batch_size=100, num_envs=2, hidden_sizes=(4,),
                        baseline="tests.user_baselines:median")) as trainer:
        (row,) = trainer.train()
        assert trainer.agent.baseline.name == "median"
    assert row["baseline_value"] > 0


@pytest.mark.parametrize("name, message", [
    ("tests.no_such_module:median", "cannot import 'tests.no_such_module'"),
    ("tests.user_baselines:nothing", "has no callable 'nothing'"),
    ("tests.user_baselines:not_a_baseline", "returned str, not a blocs.baselines.Baseline"),
])
def test_a_bad_user_baseline_is_one_line(name, message):
    from agents.trainer import Trainer

    with pytest.raises(UsageError, match=message):
        Trainer(Config(baseline=name, num_envs=1))


def test_the_config_refuses_what_is_neither_a_name_nor_a_reference():
    with pytest.raises(ConfigError, match="invalid baseline='median'"):
        Config(baseline="median")
    with pytest.raises(ConfigError, match="baseline_leave_one_out"):
        Config(baseline="none", baseline_leave_one_out=True)


def test_a_bad_user_baseline_on_the_command_line_writes_nothing(tmp_path):
    result = run_cli("experiments.train", "--epochs", "1", "--baseline", "tests.user_baselines:nothing",
                     "--logdir", str(tmp_path))
    assert_usage_error(result, "has no callable 'nothing'")
    assert not any(tmp_path.rglob("config.json"))


SMALL = ("--batch-size", "200", "--num-envs", "4", "--hidden", "8")
SHAPE = r"\[\d+, \d+\]"


@pytest.mark.parametrize("factory, message", [
    ("raising_factory", "factory(config) raised RuntimeError: factory broke"),
    ("no_argument_factory", "factory(config) raised TypeError: "),
    ("exiting_factory", r"factory(config) called sys.exit(3); user code must raise or return"),
    ("interrupting_factory", "factory(config) raised KeyboardInterrupt: not now"),
    ("raising_build", "build() raised RuntimeError: no graph"),
    ("interrupting_build", "build() raised KeyboardInterrupt: (no message)"),
    ("raising_start", "start() raised RuntimeError: no session"),
    ("shadows_loss", "metric key 'loss' is a built-in column; give the baseline's metric another key"),
])
def test_a_user_baseline_failing_before_training_is_one_line_naming_it(tmp_path, factory, message):
    result = run_cli("experiments.train", "--epochs", "2", *SMALL, "--baseline", f"tests.user_baselines:{factory}",
                     "--logdir", str(tmp_path))
    assert_usage_error(result, f"baseline 'tests.user_baselines:{factory}': ")
    assert message in result.stderr
    assert not any(tmp_path.rglob("config.json"))


@pytest.mark.parametrize("factory, message", [
    ("short_weights", rf"weights\(\) returned shape {SHAPE}, expected {SHAPE} \(one weight per step of the padded"),
    ("none_weights", r"weights\(\) returned None, expected a numpy array of shape"),
    ("list_weights", r"weights\(\) returned a list, expected a numpy array"),
    ("scalar_weights", r"weights\(\) returned a float \(1.0\), expected a numpy array"),
    ("raising_weights", r"weights\(\) raised ValueError: median of nothing"),
    ("exiting_weights", r"weights\(\) called sys.exit\(0\)"),
    ("interrupting_weights", r"weights\(\) raised KeyboardInterrupt: enough"),
    ("text_metric", r"batch_metrics\(\) returned a str \('high'\) for 'baseline_value', expected a number"),
    ("string_key_metric", r"batch_metrics\(\) returned key 'baseline_value', which is not one of its fed_metrics"),
    ("missing_metric", r"batch_metrics\(\) did not return its declared metric\(s\) above_median"),
])
def test_a_user_baseline_failing_in_training_is_one_line_naming_it(tmp_path, factory, message):
    import re

    result = run_cli("experiments.train", "--epochs", "2", *SMALL, "--baseline", f"tests.user_baselines:{factory}",
                     "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 3, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert lines[0].startswith(f"python -m experiments.train: error: baseline 'tests.user_baselines:{factory}': ")
    assert re.search(message, lines[0]), lines[0]
    assert "training stopped, 0 completed epoch(s) are saved in" in lines[0]
    assert "; fix it, then resume with: " in lines[0]


def test_a_user_baseline_failing_after_the_update_keeps_no_moved_variables(tmp_path):
    """after_update runs once the policy has taken its step: the variables are no longer those of a completed
    epoch, so nothing is saved from them."""
    result = run_cli("experiments.train", "--epochs", "2", *SMALL, "--baseline",
                     "tests.user_baselines:raising_after_update", "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 3, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert "baseline 'tests.user_baselines:raising_after_update': after_update() raised RuntimeError: fit failed; " \
           "training stopped, no epoch completed, so the run cannot be resumed" in line


def test_a_user_baseline_failing_after_some_epochs_keeps_them_and_says_how_to_resume(tmp_path):
    result = run_cli("experiments.train", "--epochs", "8", *SMALL, "--checkpoint-every", "5", "--baseline",
                     "tests.user_baselines:nan_weights_at_5", "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 3, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert "weights() returned NaN or Inf at" in line and "a baseline must return finite weights" in line
    assert "4 completed epoch(s) are saved in" in line and "resume with: " in line and "--resume" in line
    run = tmp_path / "essay-cartpole" / "r"
    assert json.loads((run / "checkpoints" / "last.json").read_text())["epochs_done"] == 4
    with open(run / "progress.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 4


@pytest.mark.parametrize("source, message", [
    ("def make(config:\n", "importing module 'broken_baseline' raised SyntaxError"),
    ("import numpy\nundefined_name\n", "importing module 'broken_baseline' raised NameError"),
    ("import sys\nsys.exit(0)\n", "importing module 'broken_baseline' called sys.exit(0)"),
])
def test_a_user_baseline_module_that_fails_at_import_is_one_line(tmp_path, source, message):
    (tmp_path / "broken_baseline.py").write_text(source)
    result = run_cli("experiments.train", "--epochs", "1", *SMALL, "--baseline", "broken_baseline:make",
                     "--logdir", str(tmp_path / "logs"), cwd=tmp_path)
    assert_usage_error(result, message)
    assert not (tmp_path / "logs").exists()


USER_MEDIAN = '''import numpy as np

from blocs.baselines import Baseline
from blocs.metrics import BASELINE_VALUE, Metric

ABOVE = Metric("above_median", "baseline/above_median", "share of real steps whose weight exceeds b")
BELOW = Metric("below_median", "baseline/below_median", "share of real steps whose weight is below b")


class Median(Baseline):
    name = "median"
    fed_metrics = FED

    def weights(self, raw, batch):
        return raw - np.median(raw[batch.mask > 0]) * batch.mask

    def batch_metrics(self, raw, weights, batch):
        real = batch.mask > 0
        values = {BASELINE_VALUE: float(np.median(raw[real])), ABOVE: float(np.mean(weights[real] > 0)),
                  BELOW: float(np.mean(weights[real] < 0))}
        return {metric: values[metric] for metric in self.fed_metrics}


def make(config):
    return Median()
'''


def write_user_median(folder, fed):
    """``user_median.py`` in ``folder``, its baseline declaring the metrics ``fed``; no stale bytecode kept."""
    (folder / "user_median.py").write_text(USER_MEDIAN.replace("fed_metrics = FED", f"fed_metrics = {fed}"))
    shutil.rmtree(folder / "__pycache__", ignore_errors=True)


@pytest.fixture(scope="module")
def user_median_run(tmp_path_factory):
    """A 2-epoch run with ``--baseline user_median:make`` declaring baseline_value and above_median, made once for
    every test of the run: copy it."""
    def make(folder):
        write_user_median(folder, "(BASELINE_VALUE, ABOVE)")
        result = run_cli("experiments.train", "--epochs", "2", *SMALL, "--baseline", "user_median:make", "--logdir",
                         str(folder / "logs"), "--run-name", "r", cwd=folder)
        assert result.returncode == 0, result.stderr

    folder, _ = made_once(tmp_path_factory, "user-median-run", make)
    return folder / "logs" / "essay-cartpole" / "r"


@pytest.mark.parametrize("fed, now, difference", [
    ("(BASELINE_VALUE,)", "baseline_value", "above_median in the file but not produced now"),
    ("(BASELINE_VALUE, ABOVE, BELOW)", "baseline_value, above_median, below_median",
     "below_median produced now but missing from the file"),
    ("(BASELINE_VALUE, BELOW)", "baseline_value, below_median",
     "above_median in the file but not produced now; below_median produced now but missing from the file"),
    ("(ABOVE, BASELINE_VALUE)", "above_median, baseline_value", "the same columns in another order"),
])
def test_resume_after_the_baselines_metrics_changed_names_them_and_touches_nothing(user_median_run, tmp_path, fed,
                                                                                   now, difference):
    """Not damage: the header the first session wrote is that of the baseline's metrics as they were then."""
    run = tmp_path / "r"
    shutil.copytree(user_median_run, run)
    write_user_median(tmp_path, fed)
    before = snapshot(run)
    result = run_cli("experiments.train", "--resume", str(run), "--epochs", "3", cwd=tmp_path)
    assert_usage_error(result, f"{run / 'progress.csv'}: its columns were written by a baseline with metric(s) "
                               f"baseline_value, above_median; baseline 'user_median:make' now declares {now} "
                               f"({difference}): the baseline's metrics changed since the run started, so the run "
                               f"is not resumed; put the baseline back as it was to resume, or start a new run")
    assert "damaged" not in result.stderr
    assert snapshot(run) == before


def test_resume_with_the_baseline_put_back_continues(user_median_run, tmp_path):
    run = tmp_path / "r"
    shutil.copytree(user_median_run, run)
    write_user_median(tmp_path, "(BASELINE_VALUE, ABOVE)")
    result = run_cli("experiments.train", "--resume", str(run), "--epochs", "3", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    with open(run / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["epoch"] for r in rows] == ["0", "1", "2"] and all(r["above_median"] for r in rows)


@pytest.mark.parametrize("factory, hook", [
    ("centres_raw_in_place", "weights"),  # raw -= raw.mean(); return raw
    ("zeroes_batch_rewards", "weights"),  # batch.rew[:] = 0
    ("doubles_weights_in_metrics", "batch_metrics"),  # np.multiply(weights, 2, out=weights)
    ("scales_obs_in_feed", "feed"),  # batch.obs[..., 0] *= 2
    ("clips_mask_after_update", "after_update"),  # np.minimum(batch.mask, 0.5, out=batch.mask)
])
def test_a_user_baseline_that_modifies_the_batch_in_place_is_one_line_naming_it(tmp_path, factory, hook):
    result = run_cli("experiments.train", "--epochs", "2", *SMALL, "--baseline", f"tests.user_baselines:{factory}",
                     "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 3, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"python -m experiments.train: error: baseline 'tests.user_baselines:{factory}': {hook}() "
                           f"modified the batch or an array it was given in place ("), line
    assert "); a baseline must copy what it changes (w = raw - b, not raw -= b); training stopped, " in line


@pytest.mark.parametrize("name", ["value", "mean"])
def test_the_guard_changes_no_number_of_a_baseline_that_keeps_its_promises(name):
    """The read-only views the guard hands a user's hooks (the batch, the raw weights) feed the graph and the
    value net's fit as the arrays themselves do: the built-in baseline loaded as a user's trains to the same
    numbers, and the project writes into none of the arrays it handed out."""
    from agents.trainer import Trainer

    config = Config(epochs=3, batch_size=200, num_envs=4, hidden_sizes=(8,), value_iters=3, seed=5)
    rows = {}
    for baseline in (name, f"tests.user_baselines:guarded_{name}"):
        with Trainer(config.replace(baseline=baseline)) as trainer:
            guarded = type(trainer.agent.baseline).__name__ == "GuardedBaseline"
            rows[guarded] = [{k: "nan" if v != v else v for k, v in row.items()  # NaN: no value yet
                              if not k.startswith(("time_", "seconds"))} for row in trainer.train()]
    assert rows[True] == rows[False]


def test_the_built_in_baselines_are_not_handed_read_only_arrays():
    from agents.trainer import Trainer

    seen = []
    with Trainer(Config(epochs=1, batch_size=100, num_envs=2, hidden_sizes=(4,), baseline="mean")) as trainer:
        baseline = trainer.agent.baseline
        real = baseline.weights

        def spy(raw, batch):
            seen.append(raw.flags.writeable and batch.rew.flags.writeable)
            return real(raw, batch)

        baseline.weights = spy
        trainer.train()
    assert seen == [True]


def test_a_user_baseline_raising_keyboard_interrupt_after_some_epochs_keeps_them(tmp_path):
    """KeyboardInterrupt raised by the baseline itself is its failure, as any exception is: not a stop by
    Ctrl-C (exit 130), but exit 3 with the epochs completed before it kept and the resume command."""
    result = run_cli("experiments.train", "--epochs", "6", *SMALL, "--baseline",
                     "tests.user_baselines:interrupting_weights_at_3", "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 3, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("python -m experiments.train: error: baseline 'tests.user_baselines:"
                           "interrupting_weights_at_3': weights() raised KeyboardInterrupt: enough; training "
                           "stopped, 2 completed epoch(s) are saved in "), line
    assert "resume with: " in line and "stopped by SIGINT" not in result.stderr
    run = tmp_path / "essay-cartpole" / "r"
    assert json.loads((run / "checkpoints" / "last.json").read_text())["epochs_done"] == 2


@pytest.mark.slow  # two training processes, each importing TensorFlow
def test_a_ctrl_c_while_a_user_baseline_runs_is_still_a_stop(tmp_path):
    """A real SIGINT arriving inside the baseline's code stops the command as Ctrl-C does: before training
    (in build) nothing is trained, exit 130; in training (two of them, in weights) the completed epochs are
    kept and the resume command printed, exit 130."""
    early = run_module("experiments.train", "--epochs", "2", *SMALL, "--baseline",
                       "tests.user_baselines:ctrl_c_in_build", "--logdir", str(tmp_path))
    assert early.returncode == 130, early.stderr
    assert early.stderr.strip().splitlines() == [
        "python -m experiments.train: stopped by SIGINT before training started; nothing was trained"]
    late = run_module("experiments.train", "--epochs", "6", *SMALL, "--baseline",
                      "tests.user_baselines:two_ctrl_c_in_weights_at_3", "--logdir", str(tmp_path),
                      "--run-name", "r")
    assert late.returncode == 130, late.stderr
    assert "stopped by SIGINT: 2 completed epoch(s) are saved in" in late.stderr, late.stderr
    assert "resume with: " in late.stderr and "error" not in late.stderr and "Traceback" not in late.stderr
