"""What ``python -m experiments.train`` leaves for comparing runs: HParams in every run, and a folder name
that says when ``--env`` replaced the preset's env."""
import csv
import glob
import os

import pytest

from tests.helpers import run_cli


def event_values(run_dir):
    from blocs.tf1 import tf1

    values = {}
    for path in sorted(glob.glob(os.path.join(run_dir, "events.out.tfevents.*"))):
        for event in tf1.train.summary_iterator(path):
            for value in event.summary.value:
                values[value.tag] = value
    return values


def test_a_single_training_run_writes_hparams(finished_run):
    """The HParams dashboard lists a hand-made run as it lists a sweep's: its config and final metrics."""
    from tensorboard.plugins.hparams import api_pb2, metadata

    values = event_values(finished_run)
    info = metadata.parse_session_start_info_plugin_data(
        values[metadata.SESSION_START_INFO_TAG].metadata.plugin_data.content)
    assert info.hparams["seed"].number_value == 0
    assert info.hparams["batch_size"].number_value == 300
    assert info.hparams["hidden_sizes"].string_value == "8"
    assert info.hparams["env_id"].string_value == "CartPole-v0"
    assert "name" not in info.hparams
    assert info.group_name == "essay-cartpole/done"
    content = values[metadata.SESSION_END_INFO_TAG].metadata.plugin_data.content
    end = metadata.parse_session_end_info_plugin_data(content)
    assert end.status == api_pb2.STATUS_SUCCESS
    with open(os.path.join(finished_run, "progress.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    assert values["summary/epochs"].simple_value == len(rows) == 3
    assert values["summary/return_average"].simple_value == pytest.approx(float(rows[-1]["return_mean"]))


def test_a_run_on_another_env_is_filed_under_a_name_that_says_so(tmp_path):
    result = run_cli("experiments.train", "--env", "CartPole-v1", "--epochs", "1", "--batch-size", "200",
                        "--num-envs", "2", "--hidden", "8", "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 0, result.stderr
    assert os.listdir(tmp_path) == ["essay-cartpole@CartPole-v1"]
    assert os.path.isfile(tmp_path / "essay-cartpole@CartPole-v1" / "r" / "config.json")
    assert "essay-cartpole@CartPole-v1 --host 127.0.0.1" in result.stdout  # the printed tensorboard command


def test_experiment_names():
    from experiments.presets import get_preset
    from experiments.train import experiment_name

    preset = get_preset("essay-cartpole")
    assert experiment_name(preset, "essay-cartpole") == "essay-cartpole"
    assert experiment_name(preset.replace(lr=0.5), "essay-cartpole") == "essay-cartpole"
    assert experiment_name(preset.replace(env_id="CartPole-v1"), "essay-cartpole") == "essay-cartpole@CartPole-v1"
    assert experiment_name(preset.replace(env_id="mypkg.myenv:MyEnv-v0"), "essay-cartpole") == \
        "essay-cartpole@mypkg.myenv-MyEnv-v0"
