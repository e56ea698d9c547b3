"""Recordings that are what they say: every frame is kept in the GIF, identical ones too.

The envs below are registered on import (``tests.test_recorded_frames:ID``, their module named from
``__name__``): each renders one kind of frame."""
import glob
import io
import json
import os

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
