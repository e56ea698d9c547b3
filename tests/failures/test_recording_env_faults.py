"""An env's code failing where only a recording run calls it, one line each and no traceback: its ``close()``
after the last epoch (the training's env and the recorded episodes' env), a ``KeyboardInterrupt`` raised by
its ``render()`` in the rendering process (whose traceback that process would print), and NaN observations
only in the episode a run records (which would reach the policy as a TensorFlow error naming a graph node).
An env that cannot be filmed at all is refused before its run folder exists, as one that cannot render."""
import os

import pytest

from tests.helpers import assert_run_failed, run_module
from tests.recording_envs import FAULT

ENV = "tests.recording_envs:Filmed-v0"
SMALL = ("--epochs", "2", "--batch-size", "200", "--num-envs", "2", "--hidden", "8")


def train_with(fault, tmp_path, *flags):
    return run_module("experiments.train", "--env", ENV, *SMALL, *flags, "--logdir", str(tmp_path / "logs"),
                      env={**os.environ, FAULT: fault})


def run_folder(tmp_path):
    (experiment,) = (tmp_path / "logs").iterdir()
    (run,) = experiment.iterdir()
    return run


@pytest.mark.slow
@pytest.mark.parametrize("flags", [(), ("--record-every", "1")], ids=["training", "recording"])
def test_an_env_whose_close_raises_after_the_last_epoch_is_one_line_and_the_run_is_kept(tmp_path, flags):
    result = train_with("close-raises", tmp_path, *flags)
    assert_run_failed(result, "env 'Filmed-v0': close() raised RuntimeError: the simulator did not shut down; "
                              "after the run's last epoch: its 2 epoch(s) are complete and saved in")
    run = run_folder(tmp_path)
    assert "resume" not in result.stderr  # nothing is left to resume
    if flags:
        assert sorted(p.name for p in (run / "videos").glob("*.gif")) == ["epoch-00000.gif", "epoch-00001.gif"]


@pytest.mark.slow
def test_a_keyboard_interrupt_raised_by_render_is_the_envs_failure_in_one_line(tmp_path):
    result = train_with("render-interrupts", tmp_path, "--record-every", "1")
    assert result.returncode == 3, result.stderr  # the env's code, once training ran
    assert "Traceback" not in result.stderr
    (error,) = [line for line in result.stderr.splitlines() if ": error: " in line]
    assert "env 'Filmed-v0' failed while filming an episode" in error
    assert "(KeyboardInterrupt: the renderer raised it)" in error


@pytest.mark.slow
def test_nan_observations_only_in_the_recorded_episode_are_named_as_the_envs(tmp_path):
    result = train_with("recorded-nan", tmp_path, "--record-every", "1")
    assert_run_failed(result, "the episode recorded after epoch 0: env 'Filmed-v0': step() returned NaN or Inf "
                              "in 4 observation value(s) of the recorded episode; an env must return finite "
                              "observations and rewards")
    assert "CheckNumerics" not in result.stderr and "InvalidArgument" not in result.stderr
    assert "WARN" not in result.stderr  # gymnasium's checker says nothing beside the line


@pytest.mark.slow
@pytest.mark.parametrize("fault, message", [
    ("render-none", "env 'Filmed-v0': render() returned None, not a frame"),
    ("inner-without-mode", "env 'Filmed-v0': render() returned None, not a frame"),  # without gymnasium's warning
    ("render-five-channels", "env 'Filmed-v0': render() returned a frame of shape (8, 8, 5); a frame is H x W x 3"),
    ("fps-zero", "env 'Filmed-v0': its metadata's render_fps is 0; it must be a positive number"),
    ("fps-string", "env 'Filmed-v0': its metadata's render_fps is 'fast'; it must be a positive number"),
])
def test_an_env_that_cannot_be_filmed_is_refused_before_the_run_folder_exists(tmp_path, fault, message):
    result = train_with(fault, tmp_path, "--record-every", "1")
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()  # the one line, nothing beside it (no checker's warning)
    assert len(lines) == 1 and lines[0].startswith("python -m experiments.train: error: "), result.stderr
    assert message in lines[0]
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())


@pytest.mark.parametrize("advice, ending", [
    (None, "(MuJoCo: MUJOCO_GL=egl or osmesa)"),
    ("play", "(MuJoCo: MUJOCO_GL=egl or osmesa), or play without --record/--render"),
    ("train", "(MuJoCo: MUJOCO_GL=egl or osmesa), or leave out --record-every"),
])
def test_a_renderer_that_dies_is_told_the_way_out_of_the_command_it_failed_in(advice, ending):
    """play's flags in play's line; a recording run's own before it trains; none once it trains (the run's line
    then says how to make the films)."""
    from blocs.errors import UsageError
    from experiments.episodes import play_env, watch

    chosen = {"play": play_env.PLAY_ADVICE, "train": watch.ADVICE}.get(advice)
    env = play_env.ChildProcessEnv("tests.envs:KilledOnRender-v0", "rgb_array", advice=chosen)
    try:
        with pytest.raises(UsageError, match=r"its rendering process ended while") as caught:
            env.reset(0)
        assert str(caught.value).endswith(f"; a crash in the renderer may go away with another backend {ending}")
    finally:
        env.close()
