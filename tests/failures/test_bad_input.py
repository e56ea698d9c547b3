"""Bad input anywhere is one line naming the problem and the fix, exit code 2, nothing written."""
import os
import shlex
import subprocess
import sys

import pytest

from blocs.config import Config
from blocs.errors import ConfigError
from tests.helpers import ROOT, assert_usage_error, run_cli, run_module, without_tensorflow

HUGE = str(2 ** 70)
TRAIN_SHORT = ("--epochs", "2", "--batch-size", "200", "--num-envs", "4")
SMALL = ("--epochs", "1", "--batch-size", "100", "--num-envs", "2", "--hidden", "8")


def nothing_in(folder):
    return not os.path.exists(folder) or not any(files for _, _, files in os.walk(folder))


# --- the training command's flags ----------------------------------------------------------------------------
@pytest.mark.parametrize("args, message", [
    (("--env", "CartPole-v9"), "unknown env id 'CartPole-v9'; did you mean CartPole-v"),
    (("--env", "no_such_module_xyz:Foo-v0"), "cannot import module 'no_such_module_xyz'"),
    (("--env", "tests.envs:NoSuchEnv-v0"), "unknown env id 'NoSuchEnv-v0' after importing 'tests.envs'"),
    (("--lr", "0"), "invalid lr=0.0: must be > 0"),
    (("--lr=-1e-3",), "invalid lr=-0.001: must be > 0"),
    (("--batch-size", "0"), "invalid batch_size=0: must be >= 1"),
    (("--gamma", "1.5"), "invalid gamma=1.5: must be in (0, 1]"),
    (("--gamma", "0"), "invalid gamma=0.0: must be in (0, 1]"),
    (("--hidden", ""), "invalid hidden_sizes=(): must be at least one layer"),
    (("--hidden", "32,x"), "expected comma-separated integers"),
    (("--num-envs", "0"), "invalid num_envs=0: must be >= 1"),
    (("--epochs", "0"), "invalid epochs=0: must be >= 1"),
    (("--config", "nope"), "unknown preset 'nope'"),
    (("--env", "tests.envs:MultiDiscrete-v0"), "action space MultiDiscrete([2 3])"),
    (("--run-name", "a/b"), "expected a plain folder name"),
    (("--epochs", "two"), "invalid int value"),
])
def test_trains_bad_flags_are_one_line_exit_2_nothing_written(tmp_path, args, message):
    logdir = tmp_path / "logs"
    result = run_cli("experiments.train", *TRAIN_SHORT, *args, "--logdir", str(logdir))
    assert_usage_error(result, message)
    assert not logdir.exists()


def test_unwritable_logdir_is_a_usage_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    result = run_cli("experiments.train", *TRAIN_SHORT, "--logdir", str(blocker / "sub"))
    assert result.returncode == 2
    assert "cannot create log folder" in result.stderr and "Traceback" not in result.stderr
    assert blocker.read_text() == "not a folder"


# --- 6. seeds that do not fit int64 -----------------------------------------------------------------------
@pytest.mark.parametrize("changes, message", [
    (dict(seed=2 ** 63), "invalid seed=9223372036854775808: must be >= 0 and < 2**63"),
    (dict(seed=2 ** 70), "invalid seed=1180591620717411303424"),
    (dict(batch_size=2 ** 64), "invalid batch_size=18446744073709551616: must fit a 64-bit integer"),
    (dict(hidden_sizes=(2 ** 31,)),
     "invalid hidden_sizes=(2147483648,): must be at least one layer, each >= 1 and < 2**31"),
    (dict(value_hidden_sizes=(2 ** 40,)), "invalid value_hidden_sizes"),
    (dict(name="a\nb"), "control characters"),
])
def test_config_refuses_integers_out_of_range(changes, message):
    with pytest.raises(ConfigError) as caught:
        Config(**changes)
    assert message in str(caught.value)


def test_config_accepts_the_largest_int64_seed():
    assert Config(seed=2 ** 63 - 1).seed == 2 ** 63 - 1


def test_train_refuses_a_huge_seed_before_writing(tmp_path):
    assert_usage_error(run_cli("experiments.train", *SMALL, "--seed", HUGE, "--logdir", str(tmp_path / "l")),
                       f"invalid seed={HUGE}: must be >= 0 and < 2**63")
    assert nothing_in(tmp_path / "l")


def test_variance_refuses_a_huge_seed_before_writing(tmp_path):
    assert_usage_error(run_cli("experiments.variance", "--seed", HUGE, "--out", str(tmp_path / "v")),
                       f"invalid seed={HUGE}")
    assert not (tmp_path / "v").exists()


def test_play_refuses_a_huge_seed(finished_run):
    assert_usage_error(run_cli("experiments.play", str(finished_run), "--seed", HUGE),
                       f"--seed {HUGE}: must be >= 0, and S+i of every episode i below 2**63")


# --- 7. a sweep too large to build ------------------------------------------------------------------------
def test_sweep_refuses_a_huge_seed_list_at_once(tmp_path):
    # In a process of its own, with a time limit: a sweep that built its runs first would never end here.
    result = run_module("experiments.sweep", "--seeds", "0-99999999999", "--logdir", str(tmp_path), timeout=60)
    assert_usage_error(result, "more than 10,000 seeds; a sweep has at most 10,000 runs")
    assert nothing_in(tmp_path)


def test_sweep_refuses_a_grid_times_seeds_past_the_cap(tmp_path):
    values = ",".join(str(0.001 * (i + 1)) for i in range(11))
    result = run_module("experiments.sweep", "--seeds", "0-999", "--grid", f"lr={values}", "--logdir",
                        str(tmp_path), timeout=60)  # a process with a time limit, as above
    assert_usage_error(result, "the sweep would have 11,000 runs (11 x 1000 seed(s)); at most 10,000")
    assert nothing_in(tmp_path)


def test_parse_seeds_counts_before_building():
    from experiments.sweep_lab.grid import parse_seeds
    assert parse_seeds("0-3,2,9") == (0, 1, 2, 3, 9)
    assert len(parse_seeds("0-9999")) == 10_000


# --- 8. a sweep's env is checked before anything is written -----------------------------------------------
@pytest.mark.parametrize("env, message", [
    ("Nope-v0", "unknown env id 'Nope-v0'"),
    ("tests.envs:MultiDiscrete-v0", "is not supported; this agent handles Discrete and 1-D Box"),
    ("tests.odd_envs:EmptyObservation-v0", "has no components"),
    ("tests.envs:BrokenReset-v0", "env 'BrokenReset-v0': reset() raised RuntimeError: reset failed"),
])
def test_sweep_refuses_a_bad_env_before_writing(tmp_path, env, message):
    result = run_cli("experiments.sweep", "--env", env, "--seeds", "0", "--logdir", str(tmp_path))
    assert_usage_error(result, message)
    assert os.listdir(tmp_path) == []


def test_sweep_refuses_an_env_its_runs_cannot_record_before_writing(tmp_path):
    result = run_cli("experiments.sweep", "--env", "tests.envs:Counter-v0", "--record-every", "1", "--seeds", "0",
                     "--logdir", str(tmp_path))
    assert_usage_error(result, "env 'Counter-v0' cannot render 'rgb_array' (its render modes: none)")
    assert os.listdir(tmp_path) == []


def test_sweep_refuses_render_training_without_a_display_before_writing(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = run_cli("experiments.sweep", "--record-every", "1", "--render-training", "--seeds", "0",
                     "--logdir", str(tmp_path))
    assert_usage_error(result, "--render-training needs a display and none is set")
    assert os.listdir(tmp_path) == []


def test_render_training_on_a_display_nothing_answers_is_refused_before_writing(tmp_path, monkeypatch):
    """SDL draws off-screen when nothing answers on DISPLAY: the window would never be seen, so it is refused."""
    display = next(n for n in range(90, 200) if not os.path.exists(f"/tmp/.X11-unix/X{n}"))
    monkeypatch.setenv("DISPLAY", f":{display}")
    result = run_cli("experiments.train", *SMALL, "--record-every", "1", "--render-training", "--logdir",
                     str(tmp_path))
    assert_usage_error(result, f"a window cannot open on the display ':{display}': nothing answers there")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("module, args", [
    ("experiments.variance", ("--out", "{tmp}/v")),
    ("experiments.bisect", ("--seeds", "0")),
    ("experiments.benchmark", ("--json", "{tmp}/b.json")),
])
def test_the_tools_refuse_an_env_whose_first_reset_fails_before_anything_runs(tmp_path, module, args):
    result = run_cli(module, "--env", "tests.envs:BrokenReset-v0", *(a.format(tmp=tmp_path) for a in args))
    assert_usage_error(result, "error: env 'BrokenReset-v0': reset() raised RuntimeError: reset failed")
    assert result.stdout == "" and os.listdir(tmp_path) == []


def test_sweep_refuses_a_bad_env_among_the_grid_values_before_writing(tmp_path):
    result = run_cli("experiments.sweep", "--seeds", "0", "--grid", "env=CartPole-v0,CartPole-v9", "--logdir",
                        str(tmp_path))
    assert_usage_error(result, "unknown env id 'CartPole-v9'")
    assert os.listdir(tmp_path) == []


# --- 9. empty spaces --------------------------------------------------------------------------------------
@pytest.mark.parametrize("env, message", [
    ("tests.odd_envs:EmptyObservation-v0", "observation space Box([], [], (0,), float32) has no components"),
    ("tests.odd_envs:EmptyAction-v0", "action space Box([], [], (0,), float32) has no components"),
])
def test_train_refuses_an_empty_space_before_writing(tmp_path, env, message):
    assert_usage_error(run_cli("experiments.train", *SMALL, "--env", env, "--logdir", str(tmp_path)), message)
    assert os.listdir(tmp_path) == []


# --- 15. names and paths that break the printed commands --------------------------------------------------
@pytest.mark.parametrize("name", ["a\nb", "a\tb", "a\x1b[31mb", "a\x7fb"])
def test_train_refuses_a_run_name_with_control_characters(tmp_path, name):
    assert_usage_error(run_cli("experiments.train", *SMALL, "--logdir", str(tmp_path), "--run-name", name),
                       "control characters")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("module", ["experiments.train", "experiments.sweep"])
def test_an_empty_logdir_is_refused(tmp_path, module):
    result = run_cli(module, *SMALL, "--logdir", "", cwd=tmp_path)
    assert_usage_error(result, "expected a folder such as tb_logs, got an empty path")
    assert os.listdir(tmp_path) == []


def test_sweep_refuses_an_open_seed_range(tmp_path):
    assert_usage_error(run_cli("experiments.sweep", "--seeds", "1-", "--logdir", str(tmp_path)),
                       "--seeds '1-': expected seeds >= 0 and < 2**63")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("hidden", ["64,", ",64", "64,,64"])
def test_an_empty_layer_size_is_refused(tmp_path, hidden):
    assert_usage_error(run_cli("experiments.train", "--hidden", hidden, "--logdir", str(tmp_path)),
                       "expected comma-separated integers such as 32,32")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("run_dir, expected", [
    ("-logs/essay-cartpole/r", "./-logs/essay-cartpole/r"),
    ("-z", "./-z"),
    ("logs/it's here/r", "logs/it's here/r"),
    ("logs/$(touch x)/r", "logs/$(touch x)/r"),
])
def test_the_printed_commands_survive_the_shell(tmp_path, monkeypatch, run_dir, expected):
    from experiments.train import resume_command, tensorboard_command
    monkeypatch.chdir(tmp_path)
    words = shlex.split(resume_command(run_dir))
    assert words[1:] == ["-m", "experiments.train", "--resume", expected]
    words = shlex.split(tensorboard_command(os.path.dirname(run_dir)))
    logdir = words[words.index("--logdir") + 1]
    assert logdir == (os.path.dirname(expected) or ".") and not logdir.startswith("-")


def test_the_tensorboard_command_never_has_an_empty_logdir(tmp_path):
    (tmp_path / "essay-cartpole").mkdir()
    result = run_cli("experiments.train", *SMALL, "--logdir", "..", "--run-name", "r",
                     cwd=tmp_path / "essay-cartpole")
    assert result.returncode == 0, result.stderr
    (line,) = [ln for ln in result.stdout.splitlines() if ln.startswith("look at it: ")]
    words = shlex.split(line[len("look at it: "):])
    assert words[words.index("--logdir") + 1] == "."


# --- 16. a user module that exits at import ---------------------------------------------------------------
def test_a_module_that_exits_at_import_is_named(tmp_path):
    # In a process of its own: the module ends the interpreter it is imported in.
    result = run_module("experiments.train", *SMALL, "--env", "tests.exiting_module:X-v0", "--logdir", str(tmp_path))
    assert_usage_error(result, "importing module 'tests.exiting_module' called sys.exit(5)")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("command, message", [
    (("experiments.train", *SMALL, "--env", "interrupting_module:X-v0", "--logdir", "logs"),
     "env 'interrupting_module:X-v0': importing module 'interrupting_module' raised KeyboardInterrupt: at import"),
    (("experiments.train", *SMALL, "--baseline", "interrupting_module:make", "--logdir", "logs"),
     "baseline 'interrupting_module:make': importing module 'interrupting_module' raised KeyboardInterrupt: at "
     "import"),
    pytest.param(("experiments.bisect", "--part", "returns=interrupting_module:make"),
                 "cannot import module 'interrupting_module' (KeyboardInterrupt: at import)",
                 marks=pytest.mark.slow),  # the import waits for a worker's start (TensorFlow's import)
])
def test_a_module_that_raises_keyboard_interrupt_at_import_is_named(tmp_path, command, message):
    """Its own raise, not a Ctrl-C: a usage error naming the module, not a stop by SIGINT."""
    (tmp_path / "interrupting_module.py").write_text('raise KeyboardInterrupt("at import")\n')
    result = run_cli(*command, cwd=tmp_path)
    assert_usage_error(result, message)
    assert not (tmp_path / "logs").exists()




@pytest.mark.parametrize("flags, message", [
    (("--hidden", "2147483647"), "--hidden 2147483647: the network would have 15,032,385,531 parameters"),
    (("--hidden", "100000,100000"), "--hidden 100000,100000: the network would have 10,000,800,002 parameters"),
    (("--baseline", "value", "--value-hidden", "8000,8000"), "--value-hidden 8000,8000: the network would have"),
])
def test_train_refuses_a_network_too_large_to_build_before_building_it(tmp_path, flags, message):
    """Before TensorFlow is imported, in a process of its own where it cannot be: a check that let such a network
    through would fail there with a traceback, not build it (in the test worker, or for minutes)."""
    result = subprocess.run([sys.executable, "-c", without_tensorflow("experiments.train", "train"),
                             *flags, "--epochs", "1", "--logdir", str(tmp_path)], cwd=ROOT, capture_output=True,
                            text=True, timeout=120)
    assert_usage_error(result, message)
    assert "more than the 50,000,000 it may have" in result.stderr
    assert not any(tmp_path.iterdir())
