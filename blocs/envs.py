"""Vector environments from gymnasium ids, with errors a user can act on."""
from __future__ import annotations

import difflib
import importlib
import importlib.machinery
import os
import site
import sys
import sysconfig
import traceback
import warnings

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from blocs.commands import pip_install
from blocs.errors import USER_ERRORS, UsageError, UserCodeError, message_line, user_failure

if "DISPLAY" not in os.environ and "WAYLAND_DISPLAY" not in os.environ:
    # Headless: MuJoCo's default GL backend needs a window system; EGL renders off-screen (rgb_array frames).
    # Only a default: set MUJOCO_GL yourself to choose another backend.
    os.environ.setdefault("MUJOCO_GL", "egl")


def resolve_env_id(env_id: str) -> str:
    """Import the module of a ``package.module:EnvName-v0`` id and return the registered name.

    Plain ids are checked against the registry; an unknown id raises :class:`UsageError` with close matches.
    """
    name = env_id
    if ":" in env_id:
        module, name = env_id.split(":", 1)
        try:
            importlib.import_module(module)
        except SystemExit as exc:  # the module ended the program: say which one, instead of exiting silently
            raise UsageError(f"env {env_id!r}: importing module {module!r} called sys.exit({exc.code!r}); a module "
                             f"that registers envs must not exit when it is imported") from None
        except Exception as exc:  # any import-time failure of the user's module is a usage problem
            raise UsageError(f"env {env_id!r}: cannot import module {module!r} "
                             f"({type(exc).__name__}: {exc}); check the module path and that it is importable "
                             f"from the current directory") from None
        except KeyboardInterrupt as exc:  # the module's own raise (a stop by signal goes through)
            raise user_failure(f"env {env_id!r}", f"importing module {module!r}", exc) from None
    if name not in gym.registry:
        close = difflib.get_close_matches(name, list(gym.registry), n=3, cutoff=0.6)
        hint = f"; did you mean {', '.join(close)}?" if close else "; see gymnasium.pprint_registry() for ids"
        where = f" after importing {env_id.split(':', 1)[0]!r}" if ":" in env_id else ""
        raise UsageError(f"unknown env id {name!r}{where}{hint}")
    return name


def uninstalled_module(env_id: str) -> tuple[str, str] | None:
    """For a ``package.module:EnvName-v0`` id whose top-level package is not an installed distribution's (nor
    the standard library's): (module, where it would be imported from). None otherwise, and for plain ids.

    Found without running any of the module's code (only the import path is searched), so a caller can say
    what will be imported before it is: a run folder's ``config.json`` names its env, and importing a
    module runs it.
    """
    if ":" not in env_id:
        return None
    module = env_id.split(":", 1)[0]
    top = module.split(".")[0]
    if not top or top in sys.modules:
        return None  # already imported in this process: importing it again runs nothing
    try:
        from importlib.metadata import packages_distributions

        if top in packages_distributions():
            return None
    except Exception:  # noqa: BLE001 - broken metadata somewhere: then say where the module is
        pass
    try:
        spec = importlib.machinery.PathFinder.find_spec(top)
    except (ImportError, ValueError):
        return None
    if spec is None:
        return None  # not found: the import fails with its own message
    where = spec.origin if spec.origin not in (None, "namespace") else \
        next(iter(spec.submodule_search_locations or []), "")
    where = os.path.abspath(where) if where else "?"
    trusted = [sysconfig.get_paths().get(key) for key in ("stdlib", "platstdlib", "purelib", "platlib")]
    trusted += list(getattr(site, "getsitepackages", lambda: [])()) + [site.getusersitepackages()]
    for folder in filter(None, trusted):
        if where.startswith(os.path.abspath(folder) + os.sep):
            return None
    return module, where


def _make(maker, name: str, *args, **kwargs):
    if is_mujoco(name):
        import_mujoco(name)
    with warnings.catch_warnings():
        # CartPole-v0 is the essay's env; gymnasium flags it as out of date.
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            return maker(name, *args, **kwargs)
        except gym.error.DependencyNotInstalled as exc:
            raise UsageError(missing_extra_message(name, exc)) from None
        except UsageError:
            raise
        except USER_ERRORS as exc:  # noqa: BLE001 - the env's constructor failed: named
            raise _constructor_failure(name, exc) from None


def _constructor_failure(name: str, exc: BaseException) -> UsageError:
    if isinstance(exc, AttributeError) and "space" in str(exc):
        return UserCodeError(f"env {name!r}: {message_line(exc)}; an env must set observation_space and "
                             f"action_space in its constructor")
    return user_failure(f"env {name!r}", "making it", exc)


def env_label(env) -> str:
    """``env 'Id-v0'`` (the registered id, else the class name): how a message names an env."""
    spec = getattr(env, "spec", None)
    return f"env {getattr(spec, 'id', None) or type(env).__name__!r}"


def env_failure(env, call: str, exc: BaseException) -> UsageError:
    """The one-line UserCodeError for an env's ``call`` (``reset()``, ``step()``) that raised ``exc``, with what
    to check when it is a shape the vector env could not take."""
    from blocs.errors import user_failure

    if isinstance(exc, ReturnedValueError):
        return exc
    returned = returned_value_problem(exc)
    if returned:
        return UserCodeError(f"{env_label(env)}: {call} returned {returned}")
    error = user_failure(env_label(env), call, exc)
    if isinstance(exc, ValueError) and ("broadcast" in str(exc) or "shape" in str(exc)):
        space = getattr(env, "single_observation_space", None)
        error = UserCodeError(f"{error}; it must return observations of its observation space's shape "
                              f"{getattr(space, 'shape', '?')}")
    return error


def returned_value_problem(exc: BaseException) -> str | None:
    """What was wrong with what the env's code returned, when ``exc`` was raised by gymnasium's vector env
    storing it (a reward that is an array, say) rather than by the env's own code; None otherwise."""
    if not isinstance(exc, (ValueError, TypeError)) or exc.__traceback__ is None:
        return None
    last = traceback.extract_tb(exc.__traceback__)[-1]
    if "gymnasium" not in last.filename.replace("\\", "/").split("/") or not last.line:
        return None
    for name, what in (("reward", "a reward"), ("terminat", "a terminated flag"), ("truncat", "a truncated flag")):
        if name in last.line:
            return (f"{what} that is not a single number, which its vector env cannot store ({exc}); step() must "
                    f"return a float reward and bool flags")
    return None


class ReturnedValueError(UserCodeError):
    """What a sub-env's ``step()`` returned is not what a vector env stores (:class:`ScalarReward`)."""


class ScalarReward(gym.Wrapper):
    """A sub-env of a sync vector env, whose reward is checked as ``step()`` returns it: one that is not a scalar
    (``np.array([1.0])``) is named with its shape, where the vector env would fail storing it."""

    def step(self, action):
        result = self.env.step(action)
        if type(result[1]) not in (float, int, np.float64, np.float32) and np.ndim(result[1]) != 0:
            raise ReturnedValueError(f"{env_label(self)}: step() returned a reward of shape {np.shape(result[1])} "
                                     f"({type(result[1]).__name__}), expected a scalar (a float)")
        return result


def stepping_call(exc: BaseException) -> str:
    """Which call of the env's code a vector env's ``step()`` that raised ``exc`` was in: ``step()``, or
    ``reset()`` when a sub-env's reset raised (the vector env resets an env whose episode ended in its next
    step)."""
    tb = exc.__traceback__
    while tb is not None:
        frame = tb.tb_frame
        if frame.f_code.co_name == "reset" and isinstance(frame.f_locals.get("self"), gym.Env):
            return "reset()"
        tb = tb.tb_next
    return "step()"


def step_failure(env, exc: BaseException) -> UsageError:
    """:func:`env_failure` for a vector env's ``step()`` that raised ``exc``, named by :func:`stepping_call`
    (its own ``step()``, or a sub-env's ``reset()`` after an episode ended)."""
    return env_failure(env, stepping_call(exc), exc)


def non_finite(env, call: str, what: str, count: int) -> UserCodeError:
    """The UserCodeError for an env whose ``call`` returned NaN or Inf in ``count`` of ``what`` (observations,
    rewards)."""
    return UserCodeError(f"{env_label(env)}: {call} returned NaN or Inf in {count} {what}; an env must return "
                         f"finite observations and rewards")


def close_env(env) -> None:
    """``env.close()``; the env's code failing as one line naming it (a UserCodeError)."""
    try:
        env.close()
    except USER_ERRORS as exc:  # noqa: BLE001 - the env's code failed (a stop by signal goes through)
        raise env_failure(env, "close()", exc) from None


def reset_envs(env, seed, named=None) -> np.ndarray:
    """``env.reset(seed=seed)``'s observations (a vector env's); a failure of the env's code, or an observation
    holding NaN or Inf, as one line naming it (or ``named``, the vector env ``env`` is a part of)."""
    named = env if named is None else named
    try:
        obs = env.reset(seed=seed)[0]
    except USER_ERRORS as exc:  # noqa: BLE001 - the env's code failed (a stop by signal goes through)
        raise env_failure(named, "reset()", exc) from None
    finite = np.isfinite(obs).reshape(len(obs), -1).all(axis=1)
    if not finite.all():
        raise non_finite(named, "reset()", "observation(s)", int(np.count_nonzero(~finite)))
    return obs


def check_env(env_id: str) -> tuple[gym.Space, gym.Space]:
    """Make the env as training does (its id, any user module, its spaces) and reset it once, then close it:
    UsageError (UserCodeError for the env's own code) before anything runs. Returns its single observation and
    action spaces."""
    env = make_vector_env(env_id, 1)
    try:
        reset_envs(env, None)
        return env.single_observation_space, env.single_action_space
    finally:
        env.close()


def make_env(env_id: str, **kwargs) -> gym.Env:
    """One (non-vector) env from an id as :func:`resolve_env_id` takes it."""
    return _make(gym.make, resolve_env_id(env_id), **kwargs)


def make_vector_env(env_id: str, num_envs: int) -> gym.vector.VectorEnv:
    """``gym.make_vec``: the env's own vector entry point where it has one (CartPole), sync otherwise.

    The collector relies on next-step autoreset; any other mode is refused.
    """
    name = resolve_env_id(env_id)
    own = gym.spec(name).vector_entry_point is not None  # vectorised by its authors: its rewards are an array
    env = _make(gym.make_vec, name, num_envs=num_envs, **({} if own else {"wrappers": [ScalarReward]}))
    mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    if mode != AutoresetMode.NEXT_STEP:
        env.close()
        raise UsageError(f"env {name!r} uses autoreset mode {mode}; the collector needs NEXT_STEP")
    check_spaces(env.single_observation_space, env.single_action_space, name)
    return env


def check_spaces(observation_space: gym.Space, action_space: gym.Space, env_id: str = "env") -> None:
    """Refuse spaces this agent does not handle, naming the space: it handles Discrete and 1-D Box actions."""
    if isinstance(action_space, gym.spaces.Discrete):
        if action_space.start != 0:
            raise UsageError(f"{env_id}: Discrete action space starting at {action_space.start} is not supported; "
                             f"actions must start at 0")
    elif isinstance(action_space, gym.spaces.Box):
        if len(action_space.shape) != 1:
            raise UsageError(f"{env_id}: action space {action_space} is not supported; Box actions must be 1-D "
                             f"(shape (act_dim,)), got shape {action_space.shape}")
        if action_space.shape[0] == 0:
            raise UsageError(f"{env_id}: action space {action_space} has no components; Box actions need "
                             f"act_dim >= 1")
    else:
        raise UsageError(f"{env_id}: action space {action_space} ({type(action_space).__name__}) is not "
                         f"supported; this agent handles Discrete and 1-D Box action spaces")
    if not (isinstance(observation_space, gym.spaces.Box) and len(observation_space.shape) == 1):
        raise UsageError(f"{env_id}: observation space {observation_space} is not supported; "
                         f"this agent handles 1-D Box observations")
    if observation_space.shape[0] == 0:
        raise UsageError(f"{env_id}: observation space {observation_space} has no components; the policy needs "
                         f"observations of shape (obs_dim,) with obs_dim >= 1")


EXTRAS = {"gymnasium.envs.box2d": "box2d", "gymnasium.envs.mujoco": "mujoco"}
"""Entry-point module prefix -> the extra of this package that installs what those envs need."""


def missing_extra_message(env_id: str, exc: Exception) -> str:
    """What to install when ``gym.make`` reports a missing dependency: the extra and the pip command."""
    entry_point = str(gym.spec(env_id).entry_point)
    for prefix, extra in EXTRAS.items():
        if entry_point.startswith(prefix):
            return (f"env {env_id!r} needs the {extra!r} extra, which is not installed: "
                    f"{pip_install(f'reinforce-blocs[{extra}]')} (or {pip_install('-e', f'.[{extra}]')} in a checkout)")
    return f"env {env_id!r} needs a package that is not installed: {exc}"


MUJOCO_GL_BACKENDS = {
    "egl": "libEGL (Debian/Ubuntu package libegl1)",
    "osmesa": "libOSMesa (Debian/Ubuntu package libosmesa6)",
    "glfw": "a display and GLFW",
    "glx": "a display and libGL",
}
"""MuJoCo's OpenGL backends on Linux (``MUJOCO_GL``) -> what each needs on the machine."""
MUJOCO_GL_OFF = ("disable", "disabled", "off", "false", "0")
MUJOCO_GL_DEFAULT = ("", "enable", "enabled", "on", "true", "1")
"""``MUJOCO_GL`` values that choose MuJoCo's default backend, GLFW."""


def is_mujoco(env_id: str) -> bool:
    """Whether a registered id (or ``module:Name`` id whose module is imported) is one of gymnasium's MuJoCo envs."""
    try:
        entry_point = gym.spec(env_id.split(":", 1)[-1]).entry_point
    except gym.error.Error:
        return False
    module = entry_point if isinstance(entry_point, str) else getattr(entry_point, "__module__", "")
    return str(module).startswith("gymnasium.envs.mujoco")


def import_mujoco(env_id: str) -> None:
    """Import MuJoCo, which sets up its OpenGL backend (``MUJOCO_GL``) on import; a failure there in one line."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return  # not installed: gym.make reports the missing extra
    except Exception as exc:  # an unknown MUJOCO_GL, or the backend's library missing
        raise UsageError(gl_backend_message(env_id, exc)) from None


def gl_backend_message(env_id: str, exc: Exception) -> str:
    """One line for a MuJoCo OpenGL failure: the ``MUJOCO_GL`` in use, what it needs, and the other choices."""
    value = os.environ.get("MUJOCO_GL", "")
    backend = value.strip().lower()
    detail = (str(exc).strip().splitlines() or [""])[0]
    if backend in MUJOCO_GL_DEFAULT:
        backend = "glfw"
    headless = " or ".join(f"MUJOCO_GL={name} (headless, needs {MUJOCO_GL_BACKENDS[name].split(' (')[0]})"
                           for name in ("egl", "osmesa") if name != backend)
    if backend in MUJOCO_GL_OFF:
        return f"env {env_id!r} cannot render: MUJOCO_GL={value} turns MuJoCo's rendering off; set {headless}"
    if backend not in MUJOCO_GL_BACKENDS:
        return (f"env {env_id!r}: MUJOCO_GL={value!r} is not an OpenGL backend MuJoCo knows; set {headless}, "
                f"or unset it")
    return (f"env {env_id!r}: MuJoCo's OpenGL backend MUJOCO_GL={value or backend} failed "
            f"({type(exc).__name__}: {detail}); it needs {MUJOCO_GL_BACKENDS[backend]}: install it, or set "
            f"{headless}")


def is_discrete(action_space: gym.Space) -> bool:
    return isinstance(action_space, gym.spaces.Discrete)


def action_shape(action_space: gym.Space) -> tuple[int, ...]:
    """Per-step shape of an action: () for Discrete, (act_dim,) for a 1-D Box."""
    return () if is_discrete(action_space) else tuple(int(d) for d in action_space.shape)


def action_dtype(action_space: gym.Space) -> type:
    """int32 for Discrete (an index), float32 for Box (the raw sample, before any clipping)."""
    return np.int32 if is_discrete(action_space) else np.float32


def observation_dim(space: gym.spaces.Box) -> int:
    return int(np.prod(space.shape))
