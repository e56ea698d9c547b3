"""Recordings that are what they say: the frames an env's ``render()`` returns are checked (converted, or
refused in one line), every frame is kept in the GIF (identical ones too), and a film whose replay is not the
episode played says so in its record and on the console.

The envs below are registered on import (``tests.commands.test_recorded_frames:ID``, their module named from
``__name__``): each renders one kind of frame, or does not replay its episodes."""
import glob
import io
import json
import os
import sys

import gymnasium as gym
import numpy as np
import pytest

from tests.helpers import run_cli

SMALL = ("--batch-size", "300", "--num-envs", "2", "--hidden", "8")


class StillEnv(gym.Env):
    """``Still-v0``: episodes of ``LENGTH`` steps (reward 1 each) whose frame never changes, 2 x 2 pixels: at
    the recording's scale (0.5) the caption strip is too narrow to hold any text, so every frame is the same."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    LENGTH = 15

    def __init__(self, render_mode=None):
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.t = 0

    def length(self) -> int:
        return self.LENGTH

    def reward(self) -> float:
        return 1.0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.zeros(2, np.float32), self.reward(), self.t >= self.length(), False, {}

    def render(self):
        return np.full((2, 2, 3), 90, np.uint8)


if "Still-v0" not in gym.registry:
    gym.register("Still-v0", entry_point=StillEnv)


def env_id(name: str) -> str:
    return f"{__name__}:{name}"


def train(tmp_path, name: str, *flags):
    """A recording run of ``name`` (every epoch recorded); its result and its folder."""
    result = run_cli("experiments.train", *SMALL, "--env", env_id(name), "--epochs", "2", "--record-every", "1",
                     "--logdir", str(tmp_path), "--run-name", "r", *flags)
    folders = glob.glob(os.path.join(str(tmp_path), "*", "r"))
    return result, (folders[0] if folders else None)


def gif_frames(path):
    """The frames of a GIF as Pillow reads them (each one composed over those before)."""
    from PIL import Image, ImageSequence

    with Image.open(path) as image:
        return [np.asarray(frame.convert("RGB")) for frame in ImageSequence.Iterator(image)]


def record(run, epoch: int) -> dict:
    with open(os.path.join(run, "videos", f"epoch-{epoch:05d}.json")) as f:
        return json.load(f)


@pytest.mark.parametrize("writer", ["gif_bytes", "palette_gif_bytes"])
def test_identical_frames_each_keep_their_frame_in_the_gif(writer):
    """Pillow's GIF writer merges a frame equal to the one before into it; each is kept here, and every frame
    reads back as it was given."""
    from PIL import Image

    from experiments.episodes import frames

    still = np.full((20, 30, 3), 100, np.uint8)
    still[:2, :2] = (200, 30, 30)  # the colours of every frame are the first's (one palette taken from it)
    moved = still.copy()
    moved[5:8, 10:12] = (200, 30, 30)
    given = [still] * 5 + [moved] * 3 + [still] * 8
    data = getattr(frames, writer)(given, 10)
    with Image.open(io.BytesIO(data)) as image:
        assert image.n_frames == len(given) == 16 and image.info["loop"] == 0
    import imageio.v3 as iio

    read = iio.imread(data)
    assert read.shape == (16, 20, 30, 3)
    assert all(np.abs(read[i].astype(int) - given[i]).max() <= 8 for i in range(16))  # a palette's rounding


def test_a_still_episode_has_as_many_frames_in_its_gif_as_its_record_says(tmp_path):
    result, run = train(tmp_path, "Still-v0")
    assert result.returncode == 0, result.stderr
    for epoch in (0, 1):
        assert record(run, epoch)["frames"] == StillEnv.LENGTH + 1 == 16
        assert len(gif_frames(os.path.join(run, "videos", f"epoch-{epoch:05d}.gif"))) == 16
    strip = tmp_path / "strip.png"
    drawn = run_cli("experiments.play", run, "--film-strip", str(strip))
    assert drawn.returncode == 0 and strip.exists(), drawn.stderr


# The frames a recording takes, converts and refuses.


class FloatEnv(StillEnv):
    """``Float-v0``: float frames in [0, 1], a grey of 0.8 (204 once made uint8)."""

    def render(self):
        return np.full((16, 24, 3), 0.8, np.float32)


class HotFloatEnv(StillEnv):
    """``HotFloat-v0``: float frames in [0, 255], not [0, 1]."""

    def render(self):
        return np.full((16, 24, 3), 200.0)


class GrowingEnv(StillEnv):
    """``Growing-v0``: its frames grow taller from step 3 on."""

    def render(self):
        return np.zeros((16 + 4 * (self.t >= 3), 24, 3), np.uint8)


if "Float-v0" not in gym.registry:
    gym.register("Float-v0", entry_point=FloatEnv)
    gym.register("HotFloat-v0", entry_point=HotFloatEnv)
    gym.register("Growing-v0", entry_point=GrowingEnv)


class Rendered:
    """An object standing for an env in :class:`FrameCheck`'s messages."""

    spec = gym.spec("Still-v0")


@pytest.mark.parametrize("frame, expected", [
    (np.full((3, 4, 3), 7, np.uint8), np.full((3, 4, 3), 7, np.uint8)),
    (np.full((3, 4, 4), 7, np.uint8), np.full((3, 4, 3), 7, np.uint8)),
    (np.full((3, 4), 7, np.uint8), np.full((3, 4, 3), 7, np.uint8)),
    (np.full((3, 4, 1), 7, np.uint8), np.full((3, 4, 3), 7, np.uint8)),
    (np.full((3, 4, 3), 0.8, np.float32), np.full((3, 4, 3), 204, np.uint8)),
    (np.ones((3, 4, 3)), np.full((3, 4, 3), 255, np.uint8)),
])
def test_frames_are_made_rgb_uint8(frame, expected):
    from experiments.episodes.frames import FrameCheck

    made = FrameCheck(Rendered())(frame)
    assert made.dtype == np.uint8 and made.shape == expected.shape and np.array_equal(made, expected)


@pytest.mark.parametrize("frame, message", [
    (None, "render() returned None, not a frame"),
    (np.zeros((3, 4, 2), np.uint8), "render() returned a frame of shape (3, 4, 2); a frame is H x W x 3 (RGB)"),
    (np.zeros((0, 4, 3), np.uint8), "render() returned a frame of shape (0, 4, 3)"),
    (np.zeros(5, np.uint8), "render() returned a frame of shape (5,)"),
    (np.full((3, 4, 3), 200.0), "render() returned a float64 frame with values in [200, 200]; float frames must "
                                "be in [0, 1] (or return uint8 in [0, 255])"),
    (np.full((3, 4, 3), -0.5, np.float32), "values in [-0.5, -0.5]"),
    (np.full((3, 4, 3), np.nan), "values in [nan, nan]"),
    (np.zeros((3, 4, 3), np.int64), "render() returned a frame of dtype int64; frames must be uint8 in [0, 255] "
                                    "or floats in [0, 1] (convert it with .astype(np.uint8))"),
    (np.zeros((3, 4, 3), bool), "a frame of dtype bool"),
])
def test_frames_that_cannot_be_recorded_are_refused_in_one_line(frame, message):
    from blocs.errors import UserCodeError
    from experiments.episodes.frames import FrameCheck

    with pytest.raises(UserCodeError) as caught:
        FrameCheck(Rendered())(frame)
    assert str(caught.value).startswith("env 'Still-v0': render() returned ")
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_a_frame_of_another_shape_than_the_first_is_refused():
    from blocs.errors import UserCodeError
    from experiments.episodes.frames import FrameCheck

    check = FrameCheck(Rendered())
    check(np.zeros((300, 400, 3), np.uint8))
    check(np.zeros((300, 400, 3), np.uint8))
    with pytest.raises(UserCodeError, match=r"^env 'Still-v0': render\(\) returned a frame of shape \(400, 600, 3\) "
                                            r"after frames of shape \(300, 400, 3\): every frame of a recording must "
                                            r"have one shape$"):
        check(np.zeros((400, 600, 3), np.uint8))


def test_float_frames_in_zero_one_are_recorded_as_they_look(tmp_path):
    result, run = train(tmp_path, "Float-v0")
    assert result.returncode == 0, result.stderr
    frames = gif_frames(os.path.join(run, "videos", "epoch-00000.gif"))
    from experiments.episodes.frames import CAPTION_HEIGHT

    scene = np.stack(frames)[:, CAPTION_HEIGHT:CAPTION_HEIGHT + 8, :12]  # the 16 x 24 frame at scale 0.5
    assert len(frames) == 16 and abs(float(scene.mean()) - 204) <= 2  # 0.8 x 255, not black


def test_a_frame_that_cannot_be_recorded_from_the_start_is_refused_before_the_run_folder_exists(tmp_path):
    """The renderer probes one frame as it starts (after a reset), while training has not: an env whose every
    frame would be refused is refused then, in one line, exit code 2, with no run folder."""
    result, run = train(tmp_path, "HotFloat-v0")
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    assert result.stderr.strip().splitlines()[-1] == (
        "python -m experiments.train: error: env 'HotFloat-v0': render() returned a float64 frame with values in "
        "[200, 200]; float frames must be in [0, 1] (or return uint8 in [0, 255])")
    assert run is None and os.listdir(tmp_path) == []


@pytest.mark.parametrize("name, message", [
    ("Growing-v0", "env 'Growing-v0': render() returned a frame of shape (20, 24, 3) after frames of shape "
                   "(16, 24, 3): every frame of a recording must have one shape"),
])
@pytest.mark.slow
def test_a_recording_run_refuses_frames_it_cannot_record_in_one_line(tmp_path, name, message):
    """As a renderer that fails while it films: one line naming the recording and the command that makes its
    films once the env is fixed, exit code 3 (the env's render() failed), no GIF that cannot be read."""
    result, run = train(tmp_path, name)
    assert result.returncode == 3 and "Traceback" not in result.stderr, result.stderr
    line = result.stderr.strip().splitlines()[-1]
    assert line.startswith(f"python -m experiments.train: error: the episode recorded after epoch 0: {message}; ")
    assert line.endswith(f" -m experiments.train --resume {run}")
    assert result.stderr.count("error") == 1  # before it, at most the line that says the films are being made
    assert glob.glob(os.path.join(run, "videos", "*.gif")) == []


def test_play_refuses_a_frame_of_another_shape_in_one_line():
    """``play --record``: all its episodes go to one GIF, so every frame of the recording has the first's
    shape; the frame that has not is refused where it is rendered."""
    from blocs.errors import UsageError
    from experiments.episodes.play_env import ChildProcessEnv

    env = ChildProcessEnv(env_id("Growing-v0"), "rgb_array")
    try:
        _, frame = env.reset(0)
        assert frame.shape == (16, 24, 3) and frame.dtype == np.uint8
        env.step(0)
        env.step(0)
        with pytest.raises(UsageError, match=r"^env 'Growing-v0': render\(\) returned a frame of shape \(20, 24, "
                                             r"3\) after frames of shape \(16, 24, 3\)"):
            env.step(0)
    finally:
        env.close()


def test_play_records_float_frames_as_uint8():
    from experiments.episodes.play_env import ChildProcessEnv

    env = ChildProcessEnv(env_id("Float-v0"), "rgb_array")
    try:
        _, frame = env.reset(0)
        *_, frame = env.step(1)
        assert frame.dtype == np.uint8 and frame.shape == (16, 24, 3) and (frame == 204).all()
    finally:
        env.close()


# Films that do not replay the episode played.


class DriftingEnv(StillEnv):
    """``Drifting-v0`` (and its variants): episodes whose length or rewards depend on the process the env runs
    in (TensorFlow loaded or not), not on the seed alone: replayed in the rendering process (no TensorFlow
    there), an episode played in the training process comes out another."""

    def __init__(self, render_mode=None, played=(12, 1.0), replayed=(7, 1.0)):
        super().__init__(render_mode)
        self.played, self.replayed = played, replayed

    def length(self) -> int:
        return (self.played if "tensorflow" in sys.modules else self.replayed)[0]

    def reward(self) -> float:
        return (self.played if "tensorflow" in sys.modules else self.replayed)[1]

    def render(self):
        return np.full((16, 24, 3), 10 * self.t, np.uint8)


if "Drifting-v0" not in gym.registry:
    gym.register("Drifting-v0", entry_point=DriftingEnv)
    gym.register("DriftingLonger-v0", entry_point=DriftingEnv, kwargs={"played": (7, 1.0), "replayed": (12, 1.0)})
    gym.register("DriftingRewards-v0", entry_point=DriftingEnv, kwargs={"played": (9, 1.0), "replayed": (9, 0.5)})


def test_a_deterministic_env_records_that_its_films_replayed_it(tmp_path):
    result, run = train(tmp_path, "Still-v0")
    assert result.returncode == 0, result.stderr
    assert record(run, 0)["replay"] == {"diverged": False} and "warning" not in result.stderr


@pytest.mark.parametrize("name, played, replayed, ended", [
    ("Drifting-v0", (12, 12.0), (7, 7.0), True),  # the replay ends before the actions do
    ("DriftingLonger-v0", (7, 7.0), (7, 7.0), False),  # the actions end before the replay does
    ("DriftingRewards-v0", (9, 9.0), (9, 4.5), True),  # as long, other rewards
])
def test_a_film_that_does_not_replay_its_episode_says_so(tmp_path, name, played, replayed, ended):
    """The film is still written, of the episode the replay gave; its record and one console line per recorded
    epoch say that it is not the episode played."""
    result, run = train(tmp_path, name)
    assert result.returncode == 0, result.stderr
    warnings = [line for line in result.stderr.splitlines() if line.startswith("warning: ")]
    assert len(warnings) == 2, result.stderr
    for epoch in (0, 1):
        saved = record(run, epoch)
        assert (saved["length"], saved["return"]) == played
        assert saved["replay"] == {"diverged": True, "length": played[0], "return": played[1],
                                   "replayed_length": replayed[0], "replayed_return": replayed[1],
                                   "replayed_ended": ended}
        assert len(gif_frames(os.path.join(run, "videos", f"epoch-{epoch:05d}.gif"))) == replayed[0] + 1
    assert warnings[0].startswith(f"warning: the episode recorded after epoch 0 did not replay as it was played "
                                  f"(played {played[0]} steps, return {played[1]:g}; replayed {replayed[0]} steps, "
                                  f"return {replayed[1]:g}")
    assert f"env {name!r} is not deterministic given its seed, so videos/epoch-00000.gif shows another " \
           f"episode than its .json describes" in warnings[0]
