"""``python -m experiments.train`` as a user runs it: a short run, a user's own env, its help and its examples
(its bad input is in tests/failures/test_bad_input.py)."""
import os

import pytest

from experiments.runs import CONFIG_FILE, PROGRESS_FILE
from tests.helpers import assert_usage_error, run_cli, run_module

SHORT = ("--epochs", "2", "--batch-size", "200", "--num-envs", "4")


@pytest.mark.slow
def test_short_run_writes_the_run_folder_and_prints_how_to_look(tmp_path):
    """End to end: ``python -m experiments.train`` in a process of its own, as a user starts it."""
    result = run_module("experiments.train", *SHORT, "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 0, result.stderr
    run = tmp_path / "essay-cartpole" / "r"
    assert sorted(os.listdir(run))[:2] == ["checkpoints", CONFIG_FILE]
    assert any(name.startswith("events.out.tfevents") for name in os.listdir(run))
    assert len((run / PROGRESS_FILE).read_text().splitlines()) == 3
    assert (run / "checkpoints" / "last-2.index").exists() and (run / "checkpoints" / "last.json").exists()
    out = result.stdout
    assert "epoch" in out.splitlines()[1] and "ret mean" in out.splitlines()[1]
    assert f"--logdir {tmp_path / 'essay-cartpole'} --host 127.0.0.1" in out
    assert str(run) in out
    assert "Traceback" not in result.stderr
    assert result.stderr == ""  # nothing from TensorFlow or gymnasium either, which only a process of its own shows


def test_flags_override_the_preset_in_config_json(tmp_path):
    result = run_cli("experiments.train", *SHORT, "--seed", "3", "--lr", "0.005", "--gamma", "0.99",
                        "--hidden", "16,8", "--full-return", "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 0, result.stderr
    from blocs.config import Config
    config = Config.from_json((tmp_path / "essay-cartpole" / "r" / CONFIG_FILE).read_text())
    assert (config.seed, config.lr, config.gamma, config.hidden_sizes, config.reward_to_go) == \
        (3, 0.005, 0.99, (16, 8), False)
    assert (config.epochs, config.batch_size, config.num_envs) == (2, 200, 4)


def test_run_folder_is_never_overwritten(tmp_path):
    for _ in range(2):
        result = run_cli("experiments.train", *SHORT, "--logdir", str(tmp_path), "--run-name", "same")
        assert result.returncode == 0, result.stderr
    assert sorted(os.listdir(tmp_path / "essay-cartpole")) == ["same", "same-1"]
    assert len((tmp_path / "essay-cartpole" / "same" / PROGRESS_FILE).read_text().splitlines()) == 3


def test_users_own_env_by_module_path(tmp_path):
    result = run_cli("experiments.train", *SHORT, "--env", "tests.envs:Counter-v0", "--logdir", str(tmp_path),
                        "--run-name", "counter")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "essay-cartpole@tests.envs-Counter-v0" / "counter" / PROGRESS_FILE).exists()


def test_help_documents_every_flag():
    result = run_cli("experiments.train", "--help")
    assert result.returncode == 0
    for flag in ("--config", "--env", "--epochs", "--batch-size", "--num-envs", "--seed", "--lr", "--gamma",
                 "--hidden", "--full-return", "--logdir", "--run-name"):
        assert flag in result.stdout


@pytest.mark.parametrize("module", ["experiments.train", "experiments.bisect", "experiments.sweep"])
@pytest.mark.parametrize("columns", [60, 80])
def test_help_is_wrapped_between_words_only(module, columns, monkeypatch):
    """Every preset's name (which --config's help lists) and the bisect's list of parts stay whole, at any
    width: never cut at a hyphen or in the middle."""
    import importlib

    from agents.reference.names import PART_NAMES
    from experiments.presets import PRESETS

    monkeypatch.setenv("COLUMNS", str(columns))
    text = importlib.import_module(module).build_parser().format_help()
    tokens = {token.strip(",.():;") for token in text.split()}
    for name in PRESETS:
        assert name in tokens, f"{name!r} is cut in {module} --help at {columns} columns:\n{text}"
    if module == "experiments.bisect":
        assert ",".join(PART_NAMES) in tokens, text


def test_train_help_ends_with_three_examples_that_parse():
    from experiments import train

    parser = train.build_parser()
    text = parser.format_help()
    examples = [line.strip() for line in text.split("examples:", 1)[1].splitlines()
                if line.startswith("  " + train.PROG)]
    assert len(examples) == 3, text
    for example in examples:
        parser.parse_args(example[len(train.PROG):].split())


def test_play_given_an_experiment_folder_names_the_runs_it_holds(finished_run, tmp_path):
    import shutil

    experiment = tmp_path / "essay-cartpole"
    for name in ("20260101-000000-seed0", "20260102-000000-seed1"):
        shutil.copytree(finished_run, experiment / name)
    result = run_cli("experiments.play", str(experiment))
    assert_usage_error(result, "is not a run folder but holds runs: 20260101-000000-seed0, 20260102-000000-seed1; "
                               f"pass one of them, such as {experiment / '20260102-000000-seed1'}")


def test_an_unknown_preset_gets_the_closest_name():
    assert_usage_error(run_cli("experiments.train", "--config", "essay-cartpol"),
                       "unknown preset 'essay-cartpol'; did you mean essay-cartpole?")


def test_a_command_without_presets_does_not_speak_of_one():
    from experiments import play

    text = play.build_parser().format_help()
    assert "--config" not in text and "field of the run's config.json" in text


def test_trains_examples_name_the_command_as_it_was_typed(monkeypatch):
    from experiments import train

    monkeypatch.setattr(train, "PROG", "reinforce-train")
    epilog = train.build_parser().epilog
    assert "reinforce-train --config essay-cartpole" in epilog and "python -m" not in epilog
