"""A baseline defined outside the project trains through ``--baseline package.module:factory``."""
import csv
import json

import numpy as np
import pytest

from blocs.config import Config
from blocs.errors import ConfigError, UsageError
from tests.helpers import assert_usage_error, run_cli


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
    from agents import Trainer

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
    from agents import Trainer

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
