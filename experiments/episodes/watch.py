"""Watching a run learn (``Config.record_every`` K): after epochs 0, K, 2K, ... and after the last one, one
episode of the current policy is played and recorded, into the run folder and into TensorBoard.

The episode is played here, on an env of its own without rendering, from a seed derived from the run's seed
and the epoch, with the agent's action sampler moved to a stream of that seed and put back after: the
training's random streams are untouched, so every training number is the same with or without recording.
The actions then go to the play tool's rendering child (:class:`experiments.episodes.play_env.ChildProcessEnv`, no
TensorFlow there), which replays them from the same seed, films them and encodes the GIF while the next
epochs train; the films are collected at the following epochs and at the end. What a recorded epoch leaves:

- ``videos/epoch-00010.json``, written as soon as the episode is played (before the epoch's checkpoint) with
  its seed and actions and ``"film": "owed"``, then ``videos/epoch-00010.gif`` and the record again, filmed
  (``frames``, and ``replay``: whether the film diverged from the episode played, see :func:`replay_record`):
  an episode whose film was not written is owed, and the next resume films it
  (:mod:`experiments.episodes.owed`);
- in the event file at step = epoch: the animation under :data:`IMAGE_TAG` (an image summary whose encoded
  bytes are a GIF: TensorBoard's Images dashboard plays it), and the scalars ``watch/return`` and
  ``watch/length``.

With ``Config.render_training`` a second child shows the episodes in a window (``render_mode="human"``),
the latest one whenever the window is free.
"""
from __future__ import annotations

import collections
import os
import sys

from blocs.errors import UsageError
from experiments.episodes.videos import VIDEOS_DIR, is_recorded, video_path  # noqa: F401 - read from here too

IMAGE_TAG = "watch/episode"
RETURN_TAG = "watch/return"
LENGTH_TAG = "watch/length"
SCALE = 0.5
"""Size of the recorded frames relative to the env's, as ``play --record``'s default."""
NICENESS = 10
"""The filming child's ``os.nice``: it films while the next epochs train, and yields the CPU to them."""
ADVICE = ("leave out --record-every", "record headless with --record-every K alone")
"""How a failing renderer's line ends before training starts (the command is refused); once it has started, the
run's own line says how to make the films (:func:`experiments.train.recording_failure`)."""
_STREAM_TAG = 0x7761746368
"""Mixed into the episode seeds ("watch"), so that they are not the training's."""


def episode_seed(seed: int, epoch: int) -> int:
    """The seed of epoch ``epoch``'s recorded episode (env reset and action sampling), below 2**63."""
    import numpy as np

    state = np.random.SeedSequence([seed, epoch, _STREAM_TAG]).generate_state(2, np.uint32)
    return (int(state[0]) << 31) ^ int(state[1])


def check_display() -> None:
    """UsageError when no display is set (a window cannot open)."""
    from blocs.errors import UsageError

    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UsageError("--render-training needs a display and none is set (DISPLAY); record headless with "
                         "--record-every K alone and look at the run folder's videos/")


class Watcher:
    """The recorder of one run: an epoch callback of :meth:`agents.trainer.Trainer.train`.

    Construction starts the rendering child(ren) and returns (they make their env while TensorFlow loads);
    :meth:`wait_ready` raises a one-line UsageError when the env cannot render. :meth:`attach` gives it the trainer,
    the run folder and the event file's writer. :meth:`close` collects the films still coming and ends the children.
    """

    def __init__(self, config):
        from experiments.episodes.play_env import ChildProcessEnv

        self.config = config
        if config.render_training:
            check_display()
        self.film_env = ChildProcessEnv(config.env_id, "rgb_array", SCALE, niceness=NICENESS, advice=ADVICE)
        self.window_env = ChildProcessEnv(config.env_id, "human", advice=ADVICE) if config.render_training else None
        self._pending: collections.deque = collections.deque()  # the records being filmed, in order
        self._window_busy = self._closed = False
        self.failure: RecordingFailed | None = None
        """What made recording fail during training (raised once the epoch it failed after is saved)."""
        self.env = self.trainer = self.run_dir = self.writer = self.checkpoint_dir = None

    def wait_ready(self) -> None:
        for child in (self.film_env, self.window_env):
            if child is not None:
                child.wait_ready()

    def attach(self, trainer, run_dir: str, writer, checkpoint_dir: str | None = None) -> None:
        from experiments.episodes.play_env import InProcessEnv

        self.wait_ready()
        for child in (self.film_env, self.window_env):
            if child is not None:
                child.advice = None  # from now on a failure stops the run, whose line says how to get the films
        self.trainer, self.run_dir, self.writer, self.checkpoint_dir = trainer, run_dir, writer, checkpoint_dir
        os.makedirs(os.path.join(run_dir, VIDEOS_DIR), exist_ok=True)
        if self.env is None:
            self.env = InProcessEnv(self.config.env_id)
        self._catch_up()

    def __call__(self, row: dict, summaries=()) -> None:
        """After each epoch: write the films that are ready and, at a recorded epoch, play its episode, write
        its record (before the epoch's checkpoint) and send it to be filmed. A failure is kept in
        :attr:`failure` (which asks the training to stop after this epoch, see :meth:`stop_asked`), not raised
        here: the epoch is complete, and its checkpoint is saved before the failure is reported."""
        if self.failure is not None:
            return
        epoch = row["epoch"]
        try:
            self._collect(block=False)
            if is_recorded(epoch, self.config.record_every, self.config.epochs):
                self._record(epoch)
        except Exception as exc:  # noqa: BLE001 - raised again once the epoch is saved (a signal goes through)
            self.failure = exc if isinstance(exc, RecordingFailed) else RecordingFailed(exc, epoch)

    def stop_asked(self) -> bool:
        """True once recording failed: the training stops after the epoch it failed in."""
        return self.failure is not None

    def _record(self, epoch: int) -> None:
        """Play epoch ``epoch``'s episode with the current policy, write its record, send it to be filmed."""
        from experiments.episodes import owed

        seed = episode_seed(self.config.seed, epoch)
        actions, total = self._play(seed)
        record = owed.episode_record(epoch, seed, total, actions, self.config.record_deterministic)
        owed.write_record(self.run_dir, record)
        self.writer.add_summary(_scalars({RETURN_TAG: total, LENGTH_TAG: len(actions)}), epoch)
        self._send(record, actions, window=True)

    def _play(self, seed: int):
        return play_episode(self.trainer.agent, self.env, self.config, seed)

    def _send(self, record: dict, actions, window: bool) -> None:
        title = f"epoch {record['epoch']}"
        self.film_env.send_film(record["seed"], actions, title)
        self._pending.append(record)
        if window and self.window_env is not None:
            if self._window_busy:
                self._window_busy = self.window_env.receive_film(block=False) is None
            if not self._window_busy:
                self.window_env.send_film(record["seed"], actions, title)
                self._window_busy = True

    def _catch_up(self) -> None:
        """Film what the run owes (:func:`~experiments.episodes.owed.owed_films`) before it trains on: its records
        are sent to be filmed, and the checkpoint's last epoch without a record is played again by its policy."""
        from experiments.episodes import owed

        records, again = owed.owed_films(self.run_dir, self.config, self.trainer.epoch, self.checkpoint_dir)
        epochs = owed.owed_epochs(self.run_dir, self.config, self.trainer.epoch, self.checkpoint_dir)
        if not epochs:
            return
        print(owed.owed_line(epochs), file=sys.stderr, flush=True)
        for record in records:
            self._send(record, owed.record_actions(record), window=False)
        if again is not None:
            try:
                self._record(again)
            except Exception as exc:  # noqa: BLE001 - one line naming the recording
                raise RecordingFailed(exc, again) from None

    def _collect(self, block: bool) -> None:
        """Write the films that are ready (all of them when ``block``); RecordingFailed when the renderer failed
        (no film will come, nor a wait for one at close) or a film cannot be written."""
        while self._pending:
            try:
                film = self.film_env.receive_film(block)
            except UsageError as exc:
                epoch = self._pending[0]["epoch"]
                self._pending.clear()
                raise RecordingFailed(exc, epoch) from None
            if film is None:
                return
            record = self._pending.popleft()
            try:
                self._write_film(record, film)
            except OSError as exc:
                raise RecordingFailed(exc, record["epoch"]) from None

    def _write_film(self, record: dict, film: dict) -> None:
        write_film(self.run_dir, self.config.env_id, record, film)
        self.writer.add_summary(_image(IMAGE_TAG, film), record["epoch"])

    def close(self) -> None:
        """Collect the films asked for (unless the renderer failed), then end the children and the env; closing
        again does nothing. A film overdue (:data:`~experiments.episodes.play_env.FILM_SECONDS`), a renderer that
        fails or a film that cannot be written is one RecordingFailed; the run's training is kept as it is, and
        the films not written stay owed."""
        from experiments.episodes.play_env import FilmOverdue

        if self._closed:
            return
        self._closed = True
        try:
            if self.writer is not None:
                if self._pending:
                    epochs = ", ".join(str(record["epoch"]) for record in self._pending)
                    print(f"filming the recorded episode(s) of epoch(s) {epochs} into "
                          f"{os.path.join(self.run_dir, VIDEOS_DIR)}...", file=sys.stderr, flush=True)
                try:
                    self._collect(block=True)
                    if self._window_busy:
                        self.window_env.receive_film(block=True)
                except FilmOverdue as exc:
                    raise RecordingFailed(exc, self._pending[0]["epoch"] if self._pending else None) from None
        finally:
            for each in (self.film_env, self.window_env, self.env):
                if each is not None:
                    each.close()


class RecordingFailed(Exception):
    """Recording an episode failed: playing it (the env's code: ``cause`` a UserCodeError), writing its record
    or its film (an OSError), or filming it (the renderer: a UsageError, or a film overdue). ``epoch`` is the
    recorded epoch it failed on (None when not known). The episodes recorded and not filmed stay owed."""

    def __init__(self, cause: BaseException, epoch: int | None):
        where = f"the episode recorded after epoch {epoch}" if epoch is not None else "the recorded episodes"
        super().__init__(f"{where}: {cause_text(cause)}")
        self.cause, self.epoch = cause, epoch

    @property
    def unwritable(self) -> bool:
        """Whether a file of ``videos/`` could not be written (a full disk, a read-only folder), rather than the
        env's code failing (its ``step()`` or ``reset()`` in the episode played, or its renderer)."""
        return isinstance(self.cause, OSError)


def cause_text(exc: BaseException) -> str:
    """One line for what made a recording fail: a file that cannot be written is named with the reason."""
    if isinstance(exc, OSError) and exc.filename:
        return f"cannot write {exc.filename}: {exc.strerror or exc}"
    return str(exc) or type(exc).__name__


def play_episode(agent, env, config, seed: int):
    """One episode of ``agent``'s current policy on ``env`` (an InProcessEnv) from ``seed``: its actions (an
    array) and its return. The agent's sampling stream is that of the seed meanwhile, and put back after."""
    import numpy as np

    from blocs.collector import EpisodeCap

    cap = EpisodeCap.of(config.env_id, config.batch_size)
    saved = agent.random_state()
    agent.set_sampling_stream(seed, 0)
    try:
        obs, _ = env.reset(seed)
        _check_finite(env, "reset()", obs)
        actions, total, done = [], 0.0, False
        while not done:
            batch = np.asarray(obs, np.float32).reshape(1, -1)
            action = (agent.act_deterministic(batch) if config.record_deterministic else agent.act(batch))[0]
            if not agent.discrete:  # clipped as the env receives it, as in training
                action = np.clip(action, env.action_space.low, env.action_space.high)
            obs, reward, terminated, truncated, _ = env.step(int(action) if agent.discrete else action)
            _check_finite(env, "step()", obs, reward)
            actions.append(action)
            total += reward
            done = terminated or truncated
            cap.check(len(actions), done)
    finally:
        agent.set_random_state(saved)
    return np.asarray(actions), total


def _check_finite(env, call: str, obs, reward=0.0) -> None:
    """One line, the collector's (:func:`blocs.envs.non_finite`), for a NaN or an Inf in what the recorded
    episode's env (an InProcessEnv) returned, before the policy is fed it (where it would be a TensorFlow
    error naming a graph node)."""
    import numpy as np

    from blocs.envs import non_finite

    for what, values in (("observation value(s)", obs), ("reward(s)", reward)):
        bad = int(np.count_nonzero(~np.isfinite(np.asarray(values, np.float64))))
        if bad:
            raise non_finite(env.env, call, f"{what} of the recorded episode", bad)


def write_film(run_dir: str, env_id: str, record: dict, film: dict) -> None:
    """The GIF of ``record``'s episode (whole, then renamed), then its record marked filmed (with a warning
    line when the film is not the episode played)."""
    from agents.files import write_via_temporary
    from experiments.episodes import owed

    epoch = record["epoch"]
    replay = replay_record(film, record["return"], record["length"])
    if replay["diverged"]:
        print(diverged_warning(env_id, epoch, replay), file=sys.stderr, flush=True)

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            f.write(film["gif"])

    with owed.naming(video_path(run_dir, epoch)):
        write_via_temporary(video_path(run_dir, epoch), write)
    owed.write_record(run_dir, owed.filmed_record(record, film["frames"], replay))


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
