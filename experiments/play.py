"""Watch a trained agent: ``python -m experiments.play RUN_DIR [--checkpoint best|last|PATH] ...``.

Rebuilds the agent from the run's ``config.json``, restores a checkpoint, plays episodes on one env, and
prints one row per episode and a summary. ``--record OUT.gif`` (or ``OUT.mp4`` where moviepy is installed)
writes the rendered frames, headless; the env then runs in a child process without TensorFlow
(see :mod:`experiments.episodes.play_env`). ``--film-strip OUT.png`` draws the episodes a run recorded while it trained
(:mod:`experiments.episodes.film_strip`).
"""
from __future__ import annotations

import importlib.util
import os
import sys

from blocs.config import SEED_LIMIT
from experiments.cli import stopping
from experiments.episodes.frames import CAPTION_HEIGHT  # noqa: F401 - the caption strip of every recorded frame
from experiments.cli.arguments import (INTERRUPTED_EXIT, ArgumentParser, add_config_arguments, config_from_run,
                                      display_path)

STOPPED = "interrupted"
"""What a stop by signal says."""
PROG = "python -m experiments.play"
PLAY_FIELDS = ("check_numerics", "tf_threads")
"""The config fields play may change: the others shape the graph or the training, fixed by the checkpoint."""

RECORD_FORMATS = (".gif", ".mp4")
DEFAULT_FPS = 30
"""Frames per second of a recording when the env's metadata gives no ``render_fps``."""
"""Exit code after Ctrl-C (128 + SIGINT), as the shell reports it."""


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Play a trained REINFORCE agent from its run folder.")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run folder written by experiments.train")
    p.add_argument("--checkpoint", default="best", metavar="best|last|PATH",
                   help="which parameters: the best batch's, the last epoch's, or a checkpoint path prefix "
                        "(default: best)")
    p.add_argument("--episodes", type=int, default=3, metavar="N", help="episodes to play (default 3)")
    p.add_argument("--deterministic", action="store_true",
                   help="take the most probable action instead of sampling from the policy")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="episode i resets the env with seed S+i; also seeds the action sampling (default 0)")
    p.add_argument("--render", choices=("human",), help="show the episodes in a window (needs a display)")
    p.add_argument("--record", metavar="OUT.gif|OUT.mp4",
                   help="write the rendered frames to a GIF, or an MP4 (needs moviepy: the 'video' extra)")
    p.add_argument("--scale", type=float, default=0.5, metavar="X",
                   help="size of the recorded frames relative to the env's (default 0.5)")
    p.add_argument("--film-strip", metavar="OUT.png",
                   help="draw the run's recorded episodes (trained with --record-every K) into a PNG: one row per "
                        "recorded epoch, a few frames across, labelled with the epoch and the return; plays "
                        "nothing")
    add_config_arguments(p, only=PLAY_FIELDS, preset=False)
    return p


def check_record_path(path: str) -> str:
    """The lower-case extension of a writable recording path; UsageError otherwise (nothing is written)."""
    from blocs.errors import UsageError

    if os.path.isdir(path):
        raise UsageError(f"--record {path!r} is a folder; give a file name such as {os.path.join(path, 'play.gif')}")
    ext = os.path.splitext(path)[1].lower()
    if ext not in RECORD_FORMATS:
        raise UsageError(f"--record {path!r}: unknown extension {ext or '(none)'!r}; use .gif or .mp4")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise UsageError(f"--record {path!r}: folder {folder!r} does not exist")
    if not writable_folder(folder) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        raise UsageError(f"--record {path!r}: not writable; choose another path")
    if ext == ".mp4" and importlib.util.find_spec("moviepy") is None:
        from blocs.commands import pip_install

        raise UsageError("--record to .mp4 needs moviepy, which is not installed; install the 'video' extra "
                         f"({pip_install('-e', '.[video]')}) or record a .gif")
    return ext


def writable_folder(folder: str) -> bool:
    """Whether a file can be created in ``folder`` (tried for real: permission bits do not tell root's story)."""
    import tempfile

    try:
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


def check_args(args) -> None:
    from blocs.errors import UsageError

    if args.episodes < 1:
        raise UsageError(f"--episodes {args.episodes}: must be >= 1")
    if args.seed < 0 or args.seed + args.episodes > SEED_LIMIT:
        raise UsageError(f"--seed {args.seed}: must be >= 0, and S+i of every episode i below 2**63 (an int64)")
    if not 0 < args.scale <= 4:
        raise UsageError(f"--scale {args.scale}: must be in (0, 4]")
    if args.render == "human":
        if args.record:
            raise UsageError("--render human and --record cannot be combined; record a file and open it instead")
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise UsageError("--render human needs a display and none is set (DISPLAY); use --record OUT.gif to "
                             "watch headless")


class FrameRecorder:
    """Collects rendered frames (already scaled, see :mod:`experiments.episodes.play_env`) under a caption strip; writes
    them to a GIF or an MP4 at the end.

    The GIF keeps one image per frame, also where two frames are equal (Pillow's writer would merge them):
    see :func:`experiments.episodes.frames.encode_gif`.
    """

    def __init__(self, path: str, fps: float):
        self.path = path
        self.fps = fps
        self.frames = []

    def add(self, frame, caption: str) -> None:
        from experiments.episodes.frames import caption_frame

        self.frames.append(caption_frame(frame, caption))

    def write(self) -> int:
        """Write the frames (through a temporary file and a rename); returns the number written."""
        ext = os.path.splitext(self.path)[1].lower()
        folder, base = os.path.split(os.path.abspath(self.path))
        tmp = os.path.join(folder, f".{base}.tmp{os.getpid()}{ext}")
        try:
            if ext == ".gif":
                from experiments.episodes.frames import gif_bytes

                with open(tmp, "wb") as f:
                    f.write(gif_bytes(self.frames, self.fps))
            else:
                try:
                    from moviepy import ImageSequenceClip  # moviepy >= 2
                except ImportError:
                    from moviepy.editor import ImageSequenceClip  # moviepy 1.x

                ImageSequenceClip(list(self.frames), fps=self.fps).write_videofile(tmp, logger=None)
            os.replace(tmp, self.path)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)
        return len(self.frames)


def play(agent, env, episodes: int, seed: int, deterministic: bool, recorder: FrameRecorder | None,
         cap=None) -> list:
    """Play ``episodes`` episodes; returns (return, length) per episode. Frames: s_0 .. s_L of each episode.

    ``env`` is an :class:`experiments.episodes.play_env.InProcessEnv` or
    :class:`~experiments.episodes.play_env.ChildProcessEnv`.
    ``cap`` (a :class:`blocs.collector.EpisodeCap`) ends an episode that reaches it without ending with a
    UserCodeError naming the env; None: no cap.
    """
    import numpy as np

    agent.set_sampling_stream(seed, 0)
    results = []
    for i in range(episodes):
        obs, frame = env.reset(seed + i)
        total, length, done = 0.0, 0, False
        if recorder is not None:
            recorder.add(frame, f"episode {i + 1}/{episodes}  step 0  return 0")
        while not done:
            batch = np.asarray(obs, np.float32).reshape(1, -1)
            action = agent.act_deterministic(batch)[0] if deterministic else agent.act(batch)[0]
            if agent.discrete:
                action = int(action)
            else:  # the sampled action, clipped to the bounds only as the env receives it (as in training)
                action = np.clip(action, env.action_space.low, env.action_space.high)
            obs, reward, terminated, truncated, frame = env.step(action)
            total += reward
            length += 1
            done = terminated or truncated
            if recorder is not None:
                recorder.add(frame, f"episode {i + 1}/{episodes}  step {length}  return {total:g}")
            if cap is not None:
                cap.check(length, done)
        results.append((total, length))
    return results


def check_finite(agent, prefix: str) -> None:
    """Refuse a checkpoint whose variables hold a NaN or an Inf: its policy cannot be played."""
    import numpy as np

    from blocs.errors import CheckpointError

    for variable, value in zip(agent.saved_variables, agent.session.run(agent.saved_variables)):
        value = np.asarray(value)
        if value.dtype.kind == "f" and not np.isfinite(value).all():
            raise CheckpointError(f"checkpoint {display_path(prefix)!r} holds NaN or Inf in {variable.op.name}; "
                                  f"its policy cannot be played: play another one (--checkpoint best)")


def play_finite(agent, env, args, recorder, prefix: str) -> list:
    """:func:`play`, with a policy output that is NaN or Inf (finite but huge parameters) refused in one line."""
    import numpy as np

    from blocs.errors import CheckpointError, numerics_tensor
    from blocs.tf1 import tf

    def refuse(what: str):
        return CheckpointError(f"checkpoint {display_path(prefix)!r} gives NaN or Inf in {what}; its policy cannot "
                               f"be played: play another one (--checkpoint best)")

    space = env.action_space
    original_act, original_mode = agent.act, agent.act_deterministic

    def checked(choose):
        def act(obs):
            actions = choose(obs)
            invalid = (not np.isfinite(actions).all() if agent.discrete is False
                       else bool(((actions < 0) | (actions >= space.n)).any()))
            if invalid:
                raise refuse("the policy's actions")
            return actions
        return act

    agent.act, agent.act_deterministic = checked(original_act), checked(original_mode)
    from blocs.collector import EpisodeCap

    cap = EpisodeCap.of(agent.config.env_id, agent.config.batch_size)
    try:
        return play(agent, env, args.episodes, args.seed, args.deterministic, recorder, cap)
    except tf.errors.InvalidArgumentError as exc:
        tensor = numerics_tensor(exc.message)
        if tensor is None:
            raise
        raise refuse(tensor) from None
    finally:
        agent.act, agent.act_deterministic = original_act, original_mode


def format_table(results: list) -> list[str]:
    import numpy as np

    lines = [f"{'episode':>7}  {'return':>9}  {'length':>6}", "-" * 26]
    lines += [f"{i + 1:>7d}  {ret:>9.1f}  {length:>6d}" for i, (ret, length) in enumerate(results)]
    returns = np.array([r for r, _ in results])
    lengths = np.array([n for _, n in results])
    lines.append(f"{len(results)} episode(s): return {returns.mean():.1f} ± {returns.std():.1f}, "
                 f"length {lengths.mean():.1f} ± {lengths.std():.1f}")
    return lines


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from experiments import runs

    config = config_from_run(runs.read_config(args.run_dir), args)  # a missing or bad config.json: UsageError
    if args.film_strip is not None:
        check_film_strip_flags(args)
        return draw_film_strip(args)
    check_args(args)
    if args.record:
        check_record_path(args.record)
    runs.announce_env_module(config, os.path.join(display_path(args.run_dir), runs.CONFIG_FILE))
    return play_run(args, config)


def draw_film_strip(args) -> int:
    """``--film-strip``: draw the run's recorded epochs to one image instead of playing."""
    from experiments.episodes.film_strip import owed_note, write_film_strip

    rows, damaged = write_film_strip(args.run_dir, args.film_strip)
    print(f"drew {rows} recorded epoch(s) to {display_path(args.film_strip)}")
    owed = owed_note(args.run_dir)
    if owed:
        print(f"note: {owed}", file=sys.stderr)
    if damaged:
        print(f"{PROG}: error: left out of the strip, as they cannot be read: {'; '.join(damaged)}",
              file=sys.stderr)
        return 2
    return 0


def check_film_strip_flags(args) -> None:
    """``--film-strip`` draws what the run recorded; the flags that play it are refused beside it."""
    from blocs.errors import UsageError

    if not args.film_strip:
        raise UsageError("--film-strip needs a file name: --film-strip OUT.png")
    playing = [flag for flag, given in (("--record", args.record), ("--render", args.render)) if given]
    if playing:
        raise UsageError(f"--film-strip draws the recordings the run made while it trained; {' and '.join(playing)} "
                         f"play the run again: give one or the other")


def play_run(args, config) -> int:
    """Play the run's checkpoint on its env, print the episodes' table and write any recording.

    Rendering happens in a child process without TensorFlow (see experiments.episodes.play_env), started before
    TensorFlow loads here so that the two start-ups overlap; without rendering the env stays in-process."""
    from experiments.episodes.play_env import ChildProcessEnv, InProcessEnv

    render_mode = args.render or ("rgb_array" if args.record else None)
    env = ChildProcessEnv(config.env_id, render_mode, args.scale) if render_mode else None
    try:
        from agents.reinforce import ReinforceAgent  # noqa: F401 - TensorFlow loads here, while the child starts
        from experiments.runs.run_checkpoints import of_run

        from experiments.runs.run_checkpoints import INSTEAD

        prefix = of_run(args.run_dir, instead=INSTEAD).resolve(args.checkpoint)
        if env is None:
            env = InProcessEnv(config.env_id)
        else:
            env.wait_ready()
        results, recorder = play_checkpoint(args, config, env, prefix)
        env.close()  # before the frames are encoded: the env (and its process) has nothing more to do
        for line in format_table(results):
            print(line)
        if recorder is not None:
            frames = recorder.write()
            print(f"recorded {frames} frames to {display_path(args.record)}")
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted{'; nothing recorded' if args.record else ''}", file=sys.stderr)
        return INTERRUPTED_EXIT
    finally:
        if env is not None:
            env.close()  # closing twice is harmless; this one also runs on errors and Ctrl-C
    return 0


def play_checkpoint(args, config, env, prefix: str) -> tuple:
    """The agent restored from ``prefix`` (checked finite) playing its episodes on ``env``: their results and
    the frame recorder (None without ``--record``), whose frames are not written yet."""
    from agents.reinforce import ReinforceAgent
    from blocs.envs import make_vector_env

    spaces = make_vector_env(config.env_id, 1)  # the agent is built from the single-env spaces
    spaces.close()
    with ReinforceAgent(config, spaces.single_observation_space, spaces.single_action_space) as agent:
        agent.restore(prefix)
        check_finite(agent, prefix)
        print(f"playing {display_path(prefix)} on {config.env_id}, "
              f"{'most probable action' if args.deterministic else 'sampled actions'}", flush=True)
        recorder = None
        if args.record:
            recorder = FrameRecorder(args.record, env.metadata.get("render_fps") or DEFAULT_FPS)
        results = play_finite(agent, env, args, recorder, prefix)
    return results, recorder


def entry(argv: list[str] | None = None) -> int:
    """The command, ending in one line when a signal stops it (:mod:`experiments.cli.stopping`)."""
    return stopping.entry(main, argv, PROG, STOPPED)


if __name__ == "__main__":
    sys.exit(entry())
