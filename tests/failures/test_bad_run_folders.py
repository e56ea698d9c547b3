"""Every bad input to ``--resume`` and ``experiments.play``, through the real CLI (run in this process: the
refusals are not about the process): one line, exit 2, no traceback, nothing written or overwritten."""
import csv
import glob
import importlib.util
import json
import os
import shutil

import pytest

from tests.helpers import assert_usage_error, run_cli, run_module, snapshot


def broken_copy(finished_run, tmp_path, damage):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    damage(run)
    return run


def rewrite_config(**changes):
    def damage(run):
        data = json.loads((run / "config.json").read_text())
        for key, value in changes.items():
            if value is None:
                del data[key]
            else:
                data[key] = value
        (run / "config.json").write_text(json.dumps(data))
    return damage


def truncate_config(run):
    text = (run / "config.json").read_text()
    (run / "config.json").write_text(text[:len(text) // 2])


def overwrite(pattern, data):
    def damage(run):
        paths = glob.glob(str(run / pattern))
        assert paths, pattern
        for path in paths:
            with open(path, "wb") as f:
                f.write(data)
    return damage


def truncate(pattern):
    def damage(run):
        for path in glob.glob(str(run / pattern)):
            with open(path, "rb") as f:
                head = f.read(100)
            with open(path, "wb") as f:
                f.write(head)
    return damage


def no_checkpoints(run):
    shutil.rmtree(run / "checkpoints")


def no_config(run):
    os.remove(run / "config.json")


def nothing(run):
    pass


DAMAGES = {
    "no config.json": (no_config, "has no config.json"),
    "corrupt config": (overwrite("config.json", b"{this is not json"), "config.json: config is not valid JSON"),
    "truncated config": (truncate_config, "config is not valid JSON"),
    "unknown field": (rewrite_config(bogus=1), "unknown config field(s) bogus"),
    "missing field": (rewrite_config(lr=None), "config is missing field(s) lr"),
    "invalid value": (rewrite_config(gamma=3), "invalid gamma=3"),
    "corrupt checkpoint index": (overwrite("checkpoints/last-*.index", b"garbage"), "cannot be read"),
    "truncated checkpoint data": (truncate("checkpoints/last-*.data-*"), "cannot be restored"),
    "shapes do not match": (rewrite_config(hidden_sizes=[16]),
                            "policy/dense_0/kernel has shape [4, 8] there but the config builds [4, 16]"),
}


def check_refused(result, message, before, run):
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert message in lines[0], lines[0]
    assert "Traceback" not in result.stderr
    if before is not None:
        assert snapshot(run) == before


RESUME_MESSAGES = {
    # last.json records the config the checkpoint was trained with: --resume names the edited field first.
    "shapes do not match": "was edited after the checkpoint: hidden_sizes is [16] there but the checkpoint was "
                           "trained with [8]",
}


@pytest.mark.parametrize("case", list(DAMAGES) + ["no checkpoints"])
def test_resume_refuses_a_broken_run(finished_run, tmp_path, case):
    damage, message = DAMAGES.get(case, (no_checkpoints, "has no checkpoint to resume from"))
    message = RESUME_MESSAGES.get(case, message)
    run = broken_copy(finished_run, tmp_path, damage)
    before = snapshot(run)
    check_refused(run_cli("experiments.train", "--resume", str(run), "--epochs", "5"), message, before, run)


# The config cases share their code with --resume (experiments.runs.read_config); one of them is enough here.
@pytest.mark.parametrize("case", ["no config.json", "corrupt checkpoint index", "truncated checkpoint data",
                                  "shapes do not match"])
def test_play_refuses_a_broken_run(finished_run, tmp_path, case):
    damage, message = DAMAGES[case]
    run = broken_copy(finished_run, tmp_path, damage)
    before = snapshot(run)
    out = tmp_path / "out.gif"
    check_refused(run_cli("experiments.play", str(run), "--checkpoint", "last", "--record", str(out)), message,
                  before, run)
    assert not out.exists()


@pytest.mark.parametrize("command", ["train", "play"])
def test_missing_run_folder(tmp_path, command):
    missing = tmp_path / "nope"
    args = ("experiments.train", "--resume", str(missing)) if command == "train" else ("experiments.play", str(missing))
    check_refused(run_cli(*args), f"run folder '{missing}' does not exist", None, None)
    assert not missing.exists()


@pytest.mark.parametrize("epochs, done", [(None, 3), ("3", 3), ("2", 3)])
def test_resume_of_a_finished_run_without_more_epochs(finished_run, tmp_path, epochs, done):
    run = broken_copy(finished_run, tmp_path, nothing)
    before = snapshot(run)
    extra = () if epochs is None else ("--epochs", epochs)
    total = 3 if epochs is None else int(epochs)
    check_refused(run_cli("experiments.train", "--resume", str(run), *extra),
                  f"has completed {done} of {total} epochs; pass --epochs TOTAL with TOTAL > {done}", before, run)


def test_resume_refuses_other_flags(finished_run, tmp_path):
    run = broken_copy(finished_run, tmp_path, nothing)
    before = snapshot(run)
    check_refused(run_cli("experiments.train", "--resume", str(run), "--epochs", "5", "--lr", "0.1"),
                  "only --epochs TOTAL may be given with it, not --lr", before, run)


def blocked_folder(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    return str(blocker / "out.gif")


@pytest.mark.parametrize("target, message", [
    (lambda tmp: str(tmp / "out.avi"), "unknown extension '.avi'; use .gif or .mp4"),
    (lambda tmp: str(tmp / "out"), "unknown extension '(none)'"),
    (blocked_folder, "does not exist"),
    (lambda tmp: "/proc/out.gif", "not writable"),
    (lambda tmp: str(tmp), "is a folder"),
])
def test_play_refuses_a_bad_record_path(finished_run, tmp_path, target, message):
    before = snapshot(finished_run)
    out = target(tmp_path)
    check_refused(run_cli("experiments.play", str(finished_run), "--record", out), message, before, finished_run)
    assert not os.path.isfile(out) or out.endswith("a-file")


@pytest.mark.skipif(importlib.util.find_spec("moviepy") is not None, reason="moviepy is installed")
def test_play_mp4_without_moviepy_names_the_extra(finished_run, tmp_path):
    out = tmp_path / "out.mp4"
    check_refused(run_cli("experiments.play", str(finished_run), "--record", str(out)),
                  "needs moviepy, which is not installed; install the 'video' extra", None, None)
    assert not out.exists()


@pytest.mark.parametrize("args, message", [
    (("--checkpoint", "nowhere/ck"), "no checkpoint at 'nowhere/ck'"),
    (("--episodes", "0"), "--episodes 0: must be >= 1"),
    (("--render", "human", "--record", "x.gif"), "cannot be combined"),
])
def test_play_refuses_bad_flags(finished_run, args, message):
    check_refused(run_cli("experiments.play", str(finished_run), *args), message, None, None)


@pytest.mark.skipif(importlib.util.find_spec("moviepy") is None, reason="needs the 'video' extra (moviepy)")
def test_play_records_an_mp4_where_moviepy_is_installed(finished_run, tmp_path):
    # In a subprocess: a real recording through moviepy and its ffmpeg, end to end, where the extra is installed.
    out = tmp_path / "out.mp4"
    result = run_module("experiments.play", str(finished_run), "--episodes", "1", "--scale", "0.33",
                        "--record", str(out))
    assert result.returncode == 0, result.stderr
    frames = int(result.stdout.split("recorded ")[1].split()[0])
    import imageio
    with imageio.get_reader(out) as reader:
        meta = reader.get_meta_data()
    assert abs(meta["duration"] * meta["fps"] - frames) <= 1


@pytest.mark.parametrize("env_id, message", [
    ("BrokenInit-v0", "making it raised RuntimeError: no such device"),
    ("BrokenNoActionSpace-v0", "an env must set observation_space and action_space in its constructor"),
    ("InterruptingInit-v0", "making it raised KeyboardInterrupt: no such device"),
])
def test_an_env_that_cannot_be_made_is_one_line_before_anything_is_written(tmp_path, env_id, message):
    result = run_cli("experiments.train", "--env", f"tests.envs:{env_id}", "--epochs", "2", "--batch-size", "50",
                     "--num-envs", "2", "--hidden", "8", "--logdir", str(tmp_path))
    assert_usage_error(result, f"env '{env_id}': ")
    assert message in result.stderr
    assert not any(tmp_path.iterdir())


def train_on_env(tmp_path, env_id: str, exit_code: int) -> tuple:
    """Train 2 epochs on ``tests.envs:<env_id>``, expecting ``exit_code`` and no traceback: (result, train's one
    error line). Gymnasium's own warning on an observation outside the space may come beside that line."""
    result = run_cli("experiments.train", "--env", f"tests.envs:{env_id}", "--epochs", "2", "--batch-size", "50",
                     "--num-envs", "2", "--hidden", "8", "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == exit_code, result.stderr
    assert "Traceback" not in result.stderr
    (line,) = [ln for ln in result.stderr.splitlines() if ln.startswith("python -m experiments.train:")]
    return result, line


@pytest.mark.parametrize("env_id, message", [
    ("BrokenReset-v0", "reset() raised RuntimeError: reset failed"),
    ("BrokenObsShape-v0", "reset() raised ValueError: Output array is the wrong shape; it must return observations "
                          "of its observation space's shape (2,)"),
    ("NanResetObservation-v0", "reset() returned NaN or Inf in 2 observation(s); an env must return finite "
                               "observations and rewards"),
    ("InterruptingReset-v0", "reset() raised KeyboardInterrupt: reset failed"),
])
def test_an_env_whose_first_reset_fails_is_one_line_before_anything_is_trained_or_written(tmp_path, env_id, message):
    # The first epoch's reset is taken before the run folder exists (the same call, so no number changes).
    result, line = train_on_env(tmp_path, env_id, exit_code=2)
    assert line == f"python -m experiments.train: error: env '{env_id}': {message}", line
    assert "run folder" not in result.stdout and "epoch" not in result.stdout
    assert not any(tmp_path.iterdir())


def test_an_env_whose_reset_fails_at_resume_is_one_line_and_changes_nothing(tmp_path, monkeypatch):
    common = ("--env", "tests.envs:BrokenResetWhenAsked-v0", "--batch-size", "50", "--num-envs", "2", "--hidden", "8")
    assert run_cli("experiments.train", *common, "--epochs", "1", "--logdir", str(tmp_path), "--run-name",
                   "r").returncode == 0
    run = next(p.parent for p in tmp_path.rglob("config.json"))
    before = snapshot(run)
    monkeypatch.setenv("RESET_FAILS", "1")
    result = run_cli("experiments.train", "--resume", str(run), "--epochs", "3")
    assert_usage_error(result, "error: env 'BrokenResetWhenAsked-v0': reset() raised RuntimeError: reset failed")
    assert snapshot(run) == before


@pytest.mark.parametrize("env_id, message", [
    ("BrokenResetLater-v0", "reset() raised RuntimeError: reset failed"),
    ("BrokenStep-v0", "step() raised RuntimeError: the simulator crashed"),
    ("InterruptingResetLater-v0", "reset() raised KeyboardInterrupt: reset failed"),
    ("InterruptingStep-v0", "step() raised KeyboardInterrupt: the simulator crashed"),
])
def test_an_env_failing_in_training_is_one_line_naming_it(tmp_path, env_id, message):
    _, line = train_on_env(tmp_path, env_id, exit_code=3)
    assert line.startswith(f"python -m experiments.train: error: env '{env_id}': ") and message in line, line


@pytest.mark.parametrize("env_id, error", [("BrokenStepLater-v0", "RuntimeError"),
                                           ("InterruptingStepLater-v0", "KeyboardInterrupt")])
def test_an_env_whose_step_raises_mid_run_keeps_the_completed_epochs_and_prints_the_resume_command(tmp_path, env_id,
                                                                                                   error):
    """Any exception of the env's step, KeyboardInterrupt raised by the env itself included (not a Ctrl-C)."""
    result = run_cli("experiments.train", "--env", f"tests.envs:{env_id}", "--epochs", "40", "--batch-size",
                     "200", "--num-envs", "4", "--hidden", "8", "--checkpoint-every", "5", "--logdir", str(tmp_path),
                     "--run-name", "r")
    assert result.returncode == 3, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert f"step() raised {error}: the simulator crashed; training stopped, " in line
    run = next(p.parent for p in tmp_path.rglob("config.json"))
    done = json.loads((run / "checkpoints" / "last.json").read_text())["epochs_done"]
    assert done >= 2 and f"{done} completed epoch(s) are saved in" in line and "resume with: " in line
    with open(run / "progress.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == done


def test_an_env_whose_episodes_never_end_is_stopped_at_the_cap_naming_the_env_and_the_fix(tmp_path):
    result = run_cli("experiments.train", "--env", "tests.envs:NeverEnding-v0", "--epochs", "2", "--batch-size",
                     "50", "--num-envs", "2", "--hidden", "8", "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 3, result.stderr
    (line,) = [ln for ln in result.stderr.splitlines() if ln.startswith("python -m experiments.train:")]
    assert "env 'NeverEnding-v0': an episode ran " in line and "past the cap of 10000" in line
    assert "register the env with max_episode_steps, or wrap it in gymnasium.wrappers.TimeLimit" in line


@pytest.mark.parametrize("env_id, shape", [("ArrayReward-v0", "(2,)"), ("ArrayRewardOfOne-v0", "(1,)")])
def test_a_reward_that_is_an_array_is_named_as_what_step_returned_not_as_what_it_raised(tmp_path, env_id, shape):
    result, line = train_on_env(tmp_path, env_id, exit_code=3)
    assert f"env '{env_id}': step() returned a reward of shape {shape} (ndarray), expected a scalar (a float); " \
           f"training stopped, " in line, line
    assert "step() raised" not in line and "setting an array element" not in line
