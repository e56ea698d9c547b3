"""The config flags are generated from the Config fields: every field has one, help comes from its docstring,
the documented spellings still work, the sweep's grid reads values as the flags do, and one Criterion."""
import dataclasses

import numpy as np
import pytest

from blocs import config as config_module
from blocs.config import RUN_SETTINGS, Config, field_names
from blocs.criterion import Criterion
from blocs.errors import ConfigError, UsageError
from experiments import benchmark, bisect, play, sweep, train, variance
from experiments.bisect_lab import flags as bisect_flags
from experiments.cli import arguments as cli
from experiments.sweep_lab import grid as sweep_grid
from experiments.presets import PRESETS, TARGETS
from tests.helpers import assert_usage_error, run_cli

COMMANDS = {  # command -> the fields it sets in its own way or does not honour (the rest must all have a flag)
    "train": (train.build_parser, ()),
    "sweep": (sweep.build_parser, ("name", "seed")),
    # The lab and the benchmark write no run folder: no flag of a run setting that would do nothing there.
    "variance": (variance.build_parser, RUN_SETTINGS),
    "benchmark": (benchmark.build_parser,
                  ("num_envs", *(n for n in RUN_SETTINGS if n not in ("epochs", "histogram_every")))),
}


def config_actions(parser):
    """The generated config flags of ``parser``: field -> argparse action."""
    fields = parser.get_default(cli.CONFIG_FIELDS)
    return {action.dest: action for action in parser._actions if action.dest in fields}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_field_has_a_flag_whose_help_is_its_docstring(command):
    build, own = COMMANDS[command]
    actions = config_actions(build())
    assert set(actions) == set(field_names()) - set(own)
    for name, action in actions.items():
        assert action.help.startswith(cli.help_text(name)), name
        assert "--" + name.replace("_", "-") in action.option_strings


def test_bisect_and_play_have_the_flags_of_the_fields_they_honour():
    assert set(config_actions(bisect.build_parser())) == set(bisect_flags.REFERENCE_FIELDS) | {"check_numerics"}
    assert set(config_actions(play.build_parser())) == set(play.PLAY_FIELDS)


def test_help_escapes_percent_and_keeps_a_bar(monkeypatch):
    monkeypatch.setitem(config_module.FIELD_DOCS, "lr", "Adam learning rate, e.g. 1% of 1 | or less")
    text = train.build_parser().format_help()
    assert "1% of 1 | or less" in " ".join(text.split())
    assert "1% of 1 \\| or less" in Config().markdown_table()


def parse(*args, command=train):
    parser = command.build_parser()
    return parser.parse_args(list(args))


def test_documented_spellings_and_generated_ones_set_the_same_field():
    assert parse("--hidden", "64,64").hidden_sizes == parse("--hidden-sizes", "64,64").hidden_sizes == (64, 64)
    assert parse("--env", "Acrobot-v1").env_id == parse("--env-id", "Acrobot-v1").env_id == "Acrobot-v1"
    assert parse("--value-hidden", "8").value_hidden_sizes == parse("--value-hidden-sizes", "8").value_hidden_sizes
    assert parse("--full-return").reward_to_go is False and parse("--no-reward-to-go").reward_to_go is False
    assert parse("--reward-to-go").reward_to_go is True
    assert parse("--leave-one-out").baseline_leave_one_out is True
    assert parse("--no-checks").check_numerics is False and parse("--no-check-numerics").check_numerics is False
    assert parse().reward_to_go is None  # not given: the preset's value


def test_every_field_reaches_the_config(monkeypatch):
    monkeypatch.delenv("REINFORCE_BLOCS_CHECKS", raising=False)
    args = parse("--name", "mine", "--activation", "relu", "--log-std-init", "-1", "--normalize-obs",
                 "--baseline", "mean", "--leave-one-out", "--histogram-every", "3", "--tf-threads", "2",
                 "--checkpoint-every", "4", "--keep-checkpoints", "5", "--no-checks", "--seed", "7")
    config = cli.config_from_args(args)
    assert config == PRESETS["essay-cartpole"].replace(
        name="mine", activation="relu", log_std_init=-1.0, normalize_obs=True, baseline="mean",
        baseline_leave_one_out=True, histogram_every=3, tf_threads=2, checkpoint_every=4, keep_checkpoints=5,
        check_numerics=False, seed=7)


@pytest.mark.parametrize("args, message", [
    (("--hidden", "64,"), "expected comma-separated integers such as 32,32, got '64,'"),
    (("--hidden", ",64"), "got ',64'"),
    (("--seed", str(2 ** 63)), "invalid seed=9223372036854775808: must be >= 0 and < 2**63"),
    (("--activation", "swish"), "invalid activation='swish': must be one of tanh"),
    (("--tf-threads", "0"), "invalid tf_threads=0: must be >= 1"),
    (("--histogram-every", "often"), "argument --histogram-every: invalid int value: 'often'"),
    (("--log-std-init", "nan"), "invalid log_std_init=nan: must be finite"),
    (("--config", "inverted-pendulum", "--log-std-init", "1e10"),
     "invalid log_std_init=10000000000.0: must be finite and in [-20, 20] (a standard deviation exp(log_std) from "
     "2e-9 to 5e8; far beyond, float32 overflows)"),
    (("--log-std-init", "-80"), "invalid log_std_init=-80.0: must be finite and in [-20, 20]"),
    (("--normalize-obs=yes",), "ignored explicit argument 'yes'"),
])
def test_bad_values_of_the_new_flags_are_one_line_exit_2(tmp_path, args, message):
    logdir = tmp_path / "logs"
    result = run_cli("experiments.train", "--epochs", "1", *args, "--logdir", str(logdir))
    assert_usage_error(result, message)
    assert not logdir.exists()


def test_resume_refuses_the_new_flags_too():
    parser = train.build_parser()
    for given, shown in ((("--activation", "relu"), "--activation"), (("--no-checks",), "--no-checks")):
        with pytest.raises(UsageError, match=f"not .*{shown}"):
            train.check_resume_flags(parser, parser.parse_args(["--resume", "somewhere", *given]))


# --- the sweep's grid ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("flag, text", [("--hidden", "64,64"), ("--hidden", "32"), ("--lr", "0.005"),
                                        ("--value-hidden", "16,8"), ("--batch-size", "300"), ("--env", "CartPole-v1"),
                                        ("--activation", "relu"), ("--gamma", "1e-1")])
def test_a_grid_value_is_read_as_its_flag_reads_it(flag, text):
    args = parse(flag, text)
    name = next(n for n in cli.config_overrides(args))
    assert sweep_grid.parse_grid([f"{name}={text}"]) == [(name, [(text, getattr(args, name))])]
    assert sweep_grid.parse_grid([f"{flag}={text}"]) == [(name, [(text, getattr(args, name))])]


def test_grid_list_values_are_separated_by_semicolons_and_the_old_spelling_still_reads():
    assert sweep_grid.parse_grid(["hidden_sizes=32;64,64"]) == [("hidden_sizes", [("32", (32,)), ("64,64", (64, 64))])]
    assert sweep_grid.parse_grid(["hidden=32,64x64"]) == [("hidden_sizes", [("32", (32,)), ("64x64", (64, 64))])]
    with pytest.raises(UsageError, match=r"bad value '64,' for hidden_sizes .*separate the values of a list by ';'"):
        sweep_grid.parse_grid(["hidden_sizes=32;64,"])
    with pytest.raises(UsageError, match="unknown config field 'no-checks'"):
        sweep_grid.parse_grid(["no-checks=true"])  # a flag that sets the field False is not a grid key


def test_sweep_seeds_must_fit_int64(tmp_path):
    with pytest.raises(UsageError, match="< 2\\*\\*63"):
        sweep_grid.parse_seeds(f"0,{2 ** 63}")
    result = run_cli("experiments.sweep", "--seeds", str(2 ** 63), "--logdir", str(tmp_path / "logs"))
    assert_usage_error(result, "--seeds")
    assert not (tmp_path / "logs").exists()


# --- one criterion ---------------------------------------------------------------------------------------------

def test_criterion_by_hand():
    criterion = Criterion(10.0, 3)
    assert criterion.first_epoch([0, 10, 20, 0, 0]) == 2  # (0 + 10 + 20) / 3 = 10
    assert criterion.first_epoch([29, 0, 0, 10]) is None  # one lucky epoch is not enough: 9.67, then 3.33
    assert criterion.first_epoch([30, 0]) is None  # shorter than the window
    assert Criterion(None, 3).first_epoch([100] * 5) is None  # no goal
    np.testing.assert_allclose(criterion.moving_average([3, 6, 9, 0]), [3, 4.5, 6, 5])
    assert criterion.final_average([3, 6, 9, 0]) == 5.0 and criterion.final_average([4]) == 4.0
    assert Criterion().window == 5 == TARGETS["essay-cartpole"].window
    for bad in ({"window": 0}, {"window": 2.5}, {"goal": float("inf")}):
        with pytest.raises(ConfigError):
            Criterion(**bad)


def test_targets_and_bisect_use_the_criterion():
    assert TARGETS["cartpole-v1"].criterion == Criterion(475.0, 5)
    from agents.reference.harness import Settings
    assert bisect_flags.essay_settings() == Settings.from_config(PRESETS["essay-cartpole"], Criterion(195.0, 5))
    settings = bisect_flags.settings_from_args(parse("--config", "cartpole-v1", "--window", "3", "--lr", "0.02",
                                               command=bisect))
    assert (settings.env_id, settings.epochs, settings.criterion, settings.lr) == \
        ("CartPole-v1", 100, Criterion(475.0, 3), 0.02)
    with pytest.raises(UsageError, match="reward_to_go=False, which the reference"):
        bisect_flags.settings_from_args(parse("--config", "essay-cartpole-full-return", command=bisect))
    with pytest.raises(UsageError, match="invalid --epochs 4: must be >= 5"):
        bisect_flags.settings_from_args(parse("--epochs", "4", command=bisect))


def test_the_reference_takes_its_fields_from_config():
    from agents.reference.harness import Settings
    from agents.reference.names import REFERENCE_FIELDS
    assert set(REFERENCE_FIELDS) <= set(field_names())
    assert [f.name for f in dataclasses.fields(Settings) if f.name not in REFERENCE_FIELDS] == ["criterion", "checks"]


def test_the_training_page_documents_every_fields_flag():
    import os

    from tests.helpers import ROOT
    with open(os.path.join(ROOT, "docs", "training.md"), encoding="utf-8") as f:
        page = f.read()
    for name in field_names():
        spellings = [flag for group in cli.flag_spellings(name) for flag in group]
        assert f"`{name}`" in page and any(f"`{flag}" in page or f"({flag}" in page for flag in spellings), name
