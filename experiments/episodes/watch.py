"""Watching a run learn (``Config.record_every`` K): after epochs 0, K, 2K, ... and after the last one, one
episode of the current policy is played and recorded, into the run folder and into TensorBoard.

The episode is played here, on an env of its own without rendering, from a seed derived from the run's seed
and the epoch, with the agent's action sampler moved to a stream of that seed and put back after: the
training's random streams are untouched, so every training number is the same with or without recording.
The actions then go to the play tool's rendering child (:class:`experiments.episodes.play_env.ChildProcessEnv`, no
TensorFlow there), which replays them from the same seed, films them and encodes the GIF while the next
epochs train; the films are collected at the following epochs and at the end. What a recorded epoch leaves:

- ``videos/epoch-00010.gif`` and ``videos/epoch-00010.json`` (epoch, seed, return, length, frames, and
  ``replay``: whether the film diverged from the episode played, see :func:`replay_record`);
- in the event file at step = epoch: the animation under :data:`IMAGE_TAG` (an image summary whose encoded
  bytes are a GIF: TensorBoard's Images dashboard plays it), and the scalars ``watch/return`` and
  ``watch/length``.

With ``Config.render_training`` a second child shows the episodes in a window (``render_mode="human"``),
the latest one whenever the window is free.
"""
from __future__ import annotations

import collections
import json
import os
import sys

from blocs.errors import UsageError

VIDEOS_DIR = "videos"
IMAGE_TAG = "watch/episode"
RETURN_TAG = "watch/return"
LENGTH_TAG = "watch/length"
SCALE = 0.5
"""Size of the recorded frames relative to the env's, as ``play --record``'s default."""
NICENESS = 10
"""The filming child's ``os.nice``: it films while the next epochs train, and yields the CPU to them."""
_STREAM_TAG = 0x7761746368
"""Mixed into the episode seeds ("watch"), so that they are not the training's."""


def is_recorded(epoch: int, every: int, total: int) -> bool:
    """Whether epoch ``epoch`` (from 0) of a run of ``total`` epochs is recorded with ``record_every`` ``every``."""
    return every > 0 and (epoch % every == 0 or epoch == total - 1)


def episode_seed(seed: int, epoch: int) -> int:
    """The seed of epoch ``epoch``'s recorded episode (env reset and action sampling), below 2**63."""
    import numpy as np

    state = np.random.SeedSequence([seed, epoch, _STREAM_TAG]).generate_state(2, np.uint32)
    return (int(state[0]) << 31) ^ int(state[1])


def video_path(run_dir: str, epoch: int, ext: str = ".gif") -> str:
    return os.path.join(run_dir, VIDEOS_DIR, f"epoch-{epoch:05d}{ext}")


def check_display() -> None:
    """UsageError when no display is set (a window cannot open)."""
    from blocs.errors import UsageError

    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UsageError("--render-training needs a display and none is set (DISPLAY); record headless with "
                         "--record-every K alone and look at the run folder's videos/")


class Watcher:
    """The recorder of one run: an epoch callback of :meth:`agents.trainer.Trainer.train`.

    Construction starts the rendering child(ren) and returns (they make their env while TensorFlow loads);
    :meth:`wait_ready` raises a one-line UsageError when the env cannot render. :meth:`attach` gives it the
    trainer, the run folder and the event file's writer. :meth:`close` collects the films still coming and
    ends the children.
    """

    def __init__(self, config):
        from experiments.episodes.play_env import ChildProcessEnv

        self.config = config
        if config.render_training:
            check_display()
        self.film_env = ChildProcessEnv(config.env_id, "rgb_array", SCALE, niceness=NICENESS)
        self.window_env = ChildProcessEnv(config.env_id, "human") if config.render_training else None
        self._pending: collections.deque = collections.deque()  # (epoch, seed, return, length) being filmed
        self._window_busy = self._closed = False
        self.env = self.trainer = self.run_dir = self.writer = None

    def wait_ready(self) -> None:
        for child in (self.film_env, self.window_env):
            if child is not None:
                child.wait_ready()

    def attach(self, trainer, run_dir: str, writer) -> None:
        from experiments.episodes.play_env import InProcessEnv

        self.wait_ready()
        self.trainer, self.run_dir, self.writer = trainer, run_dir, writer
        os.makedirs(os.path.join(run_dir, VIDEOS_DIR), exist_ok=True)
        if self.env is None:
            self.env = InProcessEnv(self.config.env_id)

    def __call__(self, row: dict, summaries=()) -> None:
        self._collect(block=False)
        epoch = row["epoch"]
        if not is_recorded(epoch, self.config.record_every, self.config.epochs):
            return
        seed = episode_seed(self.config.seed, epoch)
        actions, total = self._play(seed)
        self.writer.add_summary(_scalars({RETURN_TAG: total, LENGTH_TAG: len(actions)}), epoch)
        title = f"epoch {epoch}"
        self.film_env.send_film(seed, actions, title)
        self._pending.append((epoch, seed, total, len(actions)))
        if self.window_env is not None:
            if self._window_busy:
                self._window_busy = self.window_env.receive_film(block=False) is None
            if not self._window_busy:
                self.window_env.send_film(seed, actions, title)
                self._window_busy = True

    def _play(self, seed: int):
        """One episode of the current policy from ``seed``: its actions (an array) and its return."""
        import numpy as np

        from blocs.collector import EpisodeCap

        agent = self.trainer.agent
        cap = EpisodeCap.of(self.config.env_id, self.config.batch_size)
        saved = agent.random_state()
        agent.set_sampling_stream(seed, 0)
        try:
            obs, _ = self.env.reset(seed)
            actions, total, done = [], 0.0, False
            while not done:
                batch = np.asarray(obs, np.float32).reshape(1, -1)
                action = (agent.act_deterministic(batch) if self.config.record_deterministic else agent.act(batch))[0]
                if not agent.discrete:  # clipped as the env receives it, as in training
                    space = self.env.action_space
                    action = np.clip(action, space.low, space.high)
                obs, reward, terminated, truncated, _ = self.env.step(int(action) if agent.discrete else action)
                actions.append(action)
                total += reward
                done = terminated or truncated
                cap.check(len(actions), done)
        finally:
            agent.set_random_state(saved)
        return np.asarray(actions), total

    def _collect(self, block: bool) -> None:
        """Write the films that are ready (all of them when ``block``)."""
        from blocs.files import write_atomic, write_via_temporary

        while self._pending:
            try:
                film = self.film_env.receive_film(block)
            except UsageError:  # the child failed and is gone: no film will come (nor a wait for one at close)
                self._pending.clear()
                raise
            if film is None:
                return
            epoch, seed, total, length = self._pending.popleft()
            replay = replay_record(film, total, length)
            if replay["diverged"]:
                print(diverged_warning(self.config.env_id, epoch, replay), file=sys.stderr, flush=True)

            def write(tmp: str) -> None:
                with open(tmp, "wb") as f:
                    f.write(film["gif"])

            write_via_temporary(video_path(self.run_dir, epoch), write)
            write_atomic(video_path(self.run_dir, epoch, ".json"), json.dumps(
                {"epoch": epoch, "seed": seed, "return": total, "length": length, "frames": film["frames"],
                 "deterministic": self.config.record_deterministic, "replay": replay}, indent=2) + "\n")
            self.writer.add_summary(_image(IMAGE_TAG, film), epoch)

    def close(self) -> None:
        """Collect the films asked for (unless a child failed), then end the children and the env; closing again
        does nothing. A film overdue (:data:`~experiments.episodes.play_env.FILM_SECONDS`) is one UsageError
        naming the env and the films not written; the run's training is kept as it is."""
        from experiments.episodes.play_env import FilmOverdue

        if self._closed:
            return
        self._closed = True
        try:
            if self.writer is not None:
                if self._pending:
                    epochs = ", ".join(str(epoch) for epoch, *_ in self._pending)
                    print(f"filming the recorded episode(s) of epoch(s) {epochs} into "
                          f"{os.path.join(self.run_dir, VIDEOS_DIR)}...", file=sys.stderr, flush=True)
                try:
                    self._collect(block=True)
                    if self._window_busy:
                        self.window_env.receive_film(block=True)
                except FilmOverdue as exc:
                    left = ", ".join(str(epoch) for epoch, *_ in self._pending) or "none"
                    raise UsageError(f"{exc}; the training is kept; the films of epoch(s) {left} were not "
                                     f"written") from None
        finally:
            for each in (self.film_env, self.window_env, self.env):
                if each is not None:
                    each.close()


def replay_record(film: dict, total: float, length: int) -> dict:
    """The ``replay`` field of an episode's record: ``{"diverged": false}`` when the film replayed the episode
    played (the same length and return, the replay ending with the last action played); else what each gave."""
    if film["length"] == length and film["return"] == total and film["ended"]:
        return {"diverged": False}
    return {"diverged": True, "length": length, "return": total, "replayed_length": film["length"],
            "replayed_return": film["return"], "replayed_ended": film["ended"]}


def diverged_warning(env_id: str, epoch: int, replay: dict) -> str:
    """The console's line for a film that is not the episode its record describes."""
    name = env_id.split(":", 1)[-1]
    ended = "" if replay["replayed_ended"] else ", not ended when the actions ran out"
    return (f"warning: the episode recorded after epoch {epoch} did not replay as it was played (played "
            f"{replay['length']} steps, return {replay['return']:g}; replayed {replay['replayed_length']} steps, "
            f"return {replay['replayed_return']:g}{ended}): env {name!r} is not deterministic given its seed, so "
            f"{VIDEOS_DIR}/epoch-{epoch:05d}.gif shows another episode than its .json describes (its \"replay\" "
            f"field says so)")


def _scalars(values: dict):
    from blocs.tf1 import tf1

    return tf1.Summary(value=[tf1.Summary.Value(tag=tag, simple_value=float(v)) for tag, v in values.items()])


def _image(tag: str, film: dict):
    """An image summary whose encoded bytes are the GIF: TensorBoard's Images dashboard shows it animated."""
    from blocs.tf1 import tf1

    image = tf1.Summary.Image(height=film["height"], width=film["width"], colorspace=3,
                              encoded_image_string=film["gif"])
    return tf1.Summary(value=[tf1.Summary.Value(tag=tag, image=image)])


def start_watcher(config) -> Watcher | None:
    """A started :class:`Watcher` for ``config``, or None when it records nothing (``record_every`` 0)."""
    return Watcher(config) if config.record_every > 0 else None
