"""The env ``experiments.play`` plays on: in this process when nothing is rendered, in a child process when
frames are (``--record``, ``--render human``).

Why a child: on this stack MuJoCo's OpenGL renderer (EGL headless) and TensorFlow cannot share a process;
the first frame rendered next to TensorFlow, or TensorFlow loaded after a frame, is a segmentation fault.
The child is started with ``spawn`` (a forked child would inherit TensorFlow's loaded libraries) and
imports only this module, :mod:`blocs.envs`, gymnasium and the env's own modules: no TensorFlow. Every
rendering env goes through it, MuJoCo or not, so there is one code path for rendering, and any env whose
renderer clashes with TensorFlow (a user's OpenGL env too) is safe; the cost is a process start, which
overlaps TensorFlow's import in the parent.

Both kinds of env answer the same calls: ``reset(seed) -> (obs, frame)``, ``step(action) -> (obs, reward,
terminated, truncated, frame)``, ``close()``, and ``metadata`` (``render_fps``, ``render_modes``) and
``action_space``. ``frame`` is the ``rgb_array`` frame of the state reached, scaled by ``scale``, or None
when not recording. The observations are the env's own (pickled, exact), so a seed gives the same episodes
in either kind.

This module imports no TensorFlow at module level, and neither may anything it imports at module level:
the child imports it (and the parent's main module, ``experiments.play``) before it makes the env.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import warnings

from experiments.episodes import frames

JOIN_SECONDS = 5.0
"""Seconds the parent gives the child to close its env and exit before it is terminated."""
FILM_SECONDS = 120.0
"""The longest the rendering process may go without an answer while it films one recorded episode (a film of
a thousand MuJoCo frames takes a few seconds): past it, a render() that blocks or a stopped process is named
in one line instead of a wait without end."""
PLAY_ADVICE = ("play without --record/--render", "record headless with --record OUT.gif")
"""How a failing renderer's line ends (:attr:`ChildProcessEnv.advice`): the command without it, and without a window."""


def quiet_env_checker() -> None:
    """Silence gymnasium's passive env checker where the episodes are played and filmed, and its envs' warning
    that render() was called with no render mode (it then returns None): what they warn of (a frame that is not
    an array, an observation outside its space) is checked here and said in one line, and their warning would
    be printed beside that line."""
    warnings.filterwarnings("ignore", category=UserWarning, module=r"gymnasium\.utils\.passive_env_checker")
    warnings.filterwarnings("ignore", r".*calling render method without specifying any render mode", UserWarning)


def make_render_env(env_id: str, render_mode: str | None):
    """One gymnasium env of ``env_id``, rendering in ``render_mode``; headless-safe for ``rgb_array``."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    # Only where SDL draws, and only in the rendering child (never in a process that later starts a window's
    # child, which would inherit the off-screen driver): an env made without rendering needs nothing.
    if render_mode == "rgb_array":
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame draws off-screen
    elif render_mode == "human" and not os.environ.get("XDG_RUNTIME_DIR"):
        import tempfile  # SDL looks for a runtime folder as it opens a window, and complains when there is none

        runtime = os.path.join(tempfile.gettempdir(), f"reinforce-blocs-sdl-{os.getuid()}")  # one per user, kept
        os.makedirs(runtime, mode=0o700, exist_ok=True)
        os.environ["XDG_RUNTIME_DIR"] = runtime
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    from blocs.envs import import_mujoco, is_mujoco, make_env, resolve_env_id
    from blocs.errors import UsageError

    name = resolve_env_id(env_id)
    if is_mujoco(name):
        import_mujoco(name)  # its OpenGL backend set up, or one line on what fails (before the env class loads)
    declared = declared_render_modes(name)
    # Checked before making the env: an env without rendering may not even take a render_mode argument.
    # ("human" on an rgb_array env is fine: gymnasium shows its frames in a window.)
    if render_mode is not None and declared is not None and render_mode not in declared \
            and not (render_mode == "human" and "rgb_array" in declared):
        raise UsageError(cannot_render(name, render_mode, declared))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an unsupported render mode is checked below, in one line
        # Only ask for a render mode when one is wanted: plain user envs may not take the argument.
        env = make_env(env_id, **({"render_mode": render_mode} if render_mode is not None else {}))
    if render_mode is not None and render_mode not in env.metadata.get("render_modes", []):
        env.close()
        raise UsageError(cannot_render(name, render_mode, env.metadata.get("render_modes", [])))
    return env


def cannot_render(name: str, render_mode: str, modes) -> str:
    return f"env {name!r} cannot render {render_mode!r} (its render modes: {', '.join(modes) or 'none'})"


def declared_render_modes(name: str) -> list[str] | None:
    """The render modes a registered env's class declares in its metadata, or None when it declares none."""
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    entry_point = gym.spec(name).entry_point
    creator = load_env_creator(entry_point) if isinstance(entry_point, str) else entry_point
    metadata = getattr(creator, "metadata", None)
    if not isinstance(metadata, dict) or "render_modes" not in metadata:
        return None
    return list(metadata["render_modes"])


class InProcessEnv:
    """The env in this process, without rendering (``frame`` is always None)."""

    def __init__(self, env_id: str):
        self.env = make_render_env(env_id, None)
        self._closed = False
        self.metadata = dict(self.env.metadata)
        self.action_space = self.env.action_space

    def reset(self, seed: int):
        obs, _ = self._call("reset()", self.env.reset, seed=seed)
        return obs, None

    def step(self, action):
        obs, reward, terminated, truncated, _ = self._call("step()", self.env.step, action)
        return obs, float(reward), bool(terminated), bool(truncated), None

    def _call(self, call: str, method, *args, **kwargs):
        """The env's ``method``; its code failing as one line naming it (a UserCodeError)."""
        from blocs.envs import env_failure
        from blocs.errors import USER_ERRORS

        try:
            with warnings.catch_warnings():
                quiet_env_checker()
                return method(*args, **kwargs)
        except USER_ERRORS as exc:  # noqa: BLE001 - the env's code failed (a stop by signal goes through)
            raise env_failure(self.env, call, exc) from None

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._call("close()", self.env.close)


class FilmOverdue(Exception):
    """The rendering process did not answer in time (:data:`FILM_SECONDS`); the message names the env."""


class ChildProcessEnv:
    """The env in a spawned child process that never imports TensorFlow; it renders there.

    Construction starts the child and returns at once (the child makes its env while the parent goes on,
    e.g. importing TensorFlow); :meth:`wait_ready` waits for it. Any failure of the child (the env cannot be
    made, the render mode does not exist, the renderer fails, the process dies) is raised here as one
    :class:`~blocs.errors.UsageError`. :meth:`close` always ends the child: it asks, waits
    ``JOIN_SECONDS``, then terminates it.
    """

    def __init__(self, env_id: str, render_mode: str, scale: float = 1.0, niceness: int = 0,
                 advice: tuple[str, str] | None = PLAY_ADVICE):
        """``niceness`` is added to the child's (``os.nice``): filming yields the CPU to the training. ``advice``
        (:data:`PLAY_ADVICE`; None: the caller's own line says how to go on) ends the line of a failing renderer."""
        import multiprocessing

        self.env_id, self.render_mode, self.advice = env_id, render_mode, advice
        self.metadata: dict = {}
        self.action_space = None
        context = multiprocessing.get_context("spawn")
        self._conn, child_conn = context.Pipe()
        self._process = context.Process(target=serve, args=(child_conn, env_id, render_mode, scale, niceness),
                                        name="play-render-env", daemon=True)
        # The child starts with SIGINT ignored (the disposition survives exec, and Python then installs no
        # KeyboardInterrupt handler): Ctrl-C reaches the whole process group, and only the parent handles it.
        # (Signal handlers can only be set from the main thread; elsewhere the child ignores SIGINT from the
        # start of serve().)
        main_thread = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main_thread else None
        # A daemonic process (a sweep's worker) may not start children; this one ends with its parent anyway
        # (its pipe reads EOF, and a daemonic child is terminated when its parent exits), so it is allowed.
        current = multiprocessing.current_process()
        daemonic, current.daemon = current.daemon, False
        try:
            self._process.start()
        finally:
            current.daemon = daemonic
            if main_thread:
                signal.signal(signal.SIGINT, previous)
        child_conn.close()  # the child's end lives in the child only, so its death reads as EOF here
        self._ready = False

    def wait_ready(self) -> None:
        """Wait until the child has made its env (and, for ``rgb_array``, drawn the frame it probes); its
        metadata and action space are then set."""
        if not self._ready:
            info = self._receive("making the env" if self.render_mode != "rgb_array" else
                                 "making the env and drawing its first frame")
            self.metadata = {"render_fps": info["render_fps"], "render_modes": info["render_modes"]}
            self.action_space = info["action_space"]
            self._ready = True

    def reset(self, seed: int):
        self.wait_ready()
        return self._request(("reset", seed), "resetting the env")

    def step(self, action):
        return self._request(("step", action), "stepping the env")

    def _request(self, message: tuple, doing: str):
        try:
            self._conn.send(message)
        except OSError:  # the child is gone; its reason, if it sent one, is waiting in the pipe
            pass
        return self._receive(doing)

    def _receive(self, doing: str):
        from blocs.errors import UsageError

        try:
            kind, payload = self._conn.recv()
        except (EOFError, OSError):
            raise UsageError(self._death_message(doing)) from None
        if kind == "error":
            line, fixable = payload
            raise UsageError(f"{line}; {self.advice[0]}, or fix the env's renderer" if fixable and self.advice
                             else line)
        return payload

    def _death_message(self, doing: str) -> str:
        self._process.join(JOIN_SECONDS)
        code = self._process.exitcode
        if code is not None and code < 0:
            try:
                how = f"killed by {signal.Signals(-code).name}"
            except ValueError:
                how = f"killed by signal {-code}"
        else:
            how = f"exit code {code}" if code is not None else "no exit code"
        name = self.env_id.split(":", 1)[-1]
        if self.render_mode == "human":
            fix, instead = f"check that the display works (DISPLAY={os.environ.get('DISPLAY', '')!r})", 1
        else:
            fix, instead = ("a crash in the renderer may go away with another backend (MuJoCo: MUJOCO_GL=egl or "
                            "osmesa)"), 0
        return f"env {name!r}: its rendering process ended while {doing} ({how}); {fix}" + \
            (f", or {self.advice[instead]}" if self.advice else "")

    def send_film(self, seed: int, actions, title: str) -> None:
        """Ask the child to replay ``actions`` from ``reset(seed)`` and film it (:func:`film`); returns at once.
        The films come back in order through :meth:`receive_film`."""
        self.wait_ready()
        try:
            self._conn.send(("film", (seed, actions, title)))
        except OSError:  # the child is gone; receive_film reports why
            pass

    def receive_film(self, block: bool = True):
        """The next film asked for (:func:`film`'s payload), or None when ``block`` is False and it is not ready;
        :class:`FilmOverdue` when no answer came within :data:`FILM_SECONDS`."""
        if not block and not self._conn.poll():
            return None
        if not self._conn.poll(FILM_SECONDS):
            name = self.env_id.split(":", 1)[-1]
            raise FilmOverdue(f"env {name!r}: its rendering process gave no answer in {FILM_SECONDS:g} s while "
                              f"filming an episode (its render() blocks, or the process was stopped)")
        return self._receive("filming an episode")

    def close(self) -> None:
        """Ask the child to close its env and exit; terminate it if it has not within ``JOIN_SECONDS``. Closing
        again does nothing."""
        if self._conn.closed:
            return
        try:
            self._conn.send(("close", None))
        except OSError:
            pass
        # Closing our end at once also frees a child blocked sending a frame we will not read (after Ctrl-C
        # during a step): its send fails and it exits; a child waiting for a request still reads "close".
        self._conn.close()
        self._process.join(JOIN_SECONDS)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(JOIN_SECONDS)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()


def serve(conn, env_id: str, render_mode: str, scale: float, niceness: int = 0) -> None:
    """The child's loop: make the env, then answer reset/step/close from the parent until it closes. Every failure
    goes back to the parent as ``("error", (line, fixable))`` (:func:`failure_message`); nothing is printed here."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it then closes us
    if niceness:
        os.nice(niceness)
    # A renderer that failed half-way can raise again in its finalizer ("Exception ignored in __del__"):
    # the parent already has the message, so those are not printed.
    sys.unraisablehook = lambda unraisable: None
    quiet_env_checker()
    env = None
    try:
        try:
            doing = "making the env"
            env = make_render_env(env_id, render_mode)
            doing = "rendering a frame"
            probe_rendering(env, render_mode)
            conn.send(("ok", {"render_fps": env.metadata.get("render_fps"),
                              "render_modes": list(env.metadata.get("render_modes", [])),
                              "action_space": env.action_space}))
        except BaseException as exc:  # noqa: B902 - as in _answer
            conn.send(("error", failure_message(env_id, render_mode, doing, exc)))
            return
        check = frames.FrameCheck(env)  # play's frames: one recording, of one shape

        while True:
            try:
                kind, argument = conn.recv()
            except EOFError:  # the parent is gone
                return
            if kind == "close":
                return
            reply = _answer(env, env_id, render_mode, scale, kind, argument, check)
            conn.send(reply)
            if reply[0] == "error":
                return
    except OSError:  # the pipe broke: the parent is gone
        return
    finally:
        if env is not None:
            try:
                env.close()
            except Exception:
                pass
        conn.close()


def probe_rendering(env, render_mode: str) -> None:
    """Before anything is played or trained: an ``rgb_array`` env's ``render_fps`` and one frame (after a reset),
    checked as a recording checks them, so that an env that cannot be filmed is refused while the command starts
    (before a run folder exists), not after its first epoch. A UserCodeError names what is wrong."""
    import math

    from blocs.envs import env_label
    from blocs.errors import UserCodeError

    if render_mode == "human":
        env.reset(seed=0)  # a pygame env opens its window here (make_render_env gave SDL its runtime folder)
        check_window()
    if render_mode != "rgb_array":
        return
    fps = env.metadata.get("render_fps")
    if fps is not None and (isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps)
                            or fps <= 0):
        raise UserCodeError(f"{env_label(env)}: its metadata's render_fps is {fps!r}; it must be a positive number "
                            f"of frames per second (a film shows each frame for 1/render_fps s)")
    env.reset(seed=0)
    frames.FrameCheck(env)(env.render())


def check_window() -> None:
    """UsageError when a ``human`` env's window went nowhere: pygame's SDL falls back to drawing off-screen
    when nothing answers on ``DISPLAY`` (a display without a server), and the window would never be seen."""
    from blocs.errors import UsageError

    pygame = sys.modules.get("pygame")
    if pygame is not None and pygame.display.get_init() and pygame.display.get_driver() in ("offscreen", "dummy"):
        shown = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        raise UsageError(f"a window cannot open on the display {shown!r}: nothing answers there (the window would "
                         f"be drawn off-screen); start its display server, or record headless with --record-every K "
                         f"alone and look at the run folder's videos/")


def _answer(env, env_id: str, render_mode: str, scale: float, kind: str, argument, check) -> tuple:
    """One reset or step of the child's env, and its frame (checked by ``check``, a
    :class:`~experiments.episodes.frames.FrameCheck`): ``("ok", (obs, ..., frame))`` or ``("error", line)``;
    or a film (:func:`~experiments.episodes.frames.film`)."""
    doing = {"reset": "resetting the env", "film": "filming an episode"}.get(kind, "stepping the env")
    try:
        if kind == "film":
            return "ok", frames.film(env, render_mode, scale, *argument)
        if kind == "reset":
            obs, _ = env.reset(seed=argument)
            reply = (obs,)
        else:
            obs, reward, terminated, truncated, _ = env.step(argument)
            reply = (obs, float(reward), bool(terminated), bool(truncated))
        if render_mode == "rgb_array":
            doing = "rendering a frame"
            frame = frames.scale_frame(check(env.render()), scale)
        else:
            frame = None  # "human" draws its window inside reset and step
    except BaseException as exc:  # noqa: B902 - the env's own KeyboardInterrupt or SystemExit: SIGINT is ignored here
        return "error", failure_message(env_id, render_mode, doing, exc)
    return "ok", reply + (frame,)


def failure_message(env_id: str, render_mode: str | None, doing: str, exc: BaseException) -> tuple[str, bool]:
    """One line for a failure in the child, and whether the parent adds its advice to it
    (:attr:`ChildProcessEnv.advice`): a UsageError's own text and a MuJoCo backend's line say what to do."""
    from blocs.envs import gl_backend_message, is_mujoco
    from blocs.errors import UsageError, message_line

    if isinstance(exc, UsageError):
        return str(exc), False
    name = env_id.split(":", 1)[-1]
    if (doing == "rendering a frame" or render_mode == "human") and is_mujoco(env_id):
        return gl_backend_message(name, exc), False
    detail = message_line(exc, empty="")
    return f"env {name!r} failed while {doing} with render mode {render_mode!r} ({type(exc).__name__}: {detail})", True
