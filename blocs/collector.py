"""Collect complete trajectories from a gymnasium vector env into a PaddedBatch.

The hot loop does one policy call and one vector step per iteration and never loops over sub-envs in
Python: it writes whole rows of time-major buffers, and the batch is gathered from them once, at the end.
"""
from __future__ import annotations

import contextlib
from typing import Callable, NamedTuple

import gymnasium as gym
import numpy as np

from blocs.batch import PaddedBatch
from blocs.checks import CheckError
from blocs.envs import (action_dtype, action_shape, env_label, non_finite, observation_dim, reset_envs, resolve_env_id,
                        step_failure)
from blocs.errors import USER_ERRORS, UserCodeError, numerics_tensor, stopped_by_signal

ActFn = Callable[[np.ndarray], np.ndarray]

INITIAL_CAPACITY = 256
"""Vector steps preallocated before the buffers grow (doubling)."""


class Collector:
    """Runs a policy on a vector env and returns batches of complete trajectories.

    Rules, each one a silent error when broken:
    - s_t is stored with the a_t chosen from it and the reward r_{t+1} that followed;
    - the step after an episode end (next-step autoreset: action ignored, reward 0) is never data;
    - a trajectory starts only at a reset observation, and only while the steps completed plus the steps
      in progress are below ``batch_size``; every started trajectory runs to its end and is used;
    - for a Box action space the stored action is the raw sample the log-prob is computed on; only the
      copy handed to the env is clipped to the action bounds.

    The buffers are time-major, one row per vector step holding every sub-env: the hot loop writes whole
    rows (no per-sub-env indexing), and a trajectory is a (sub-env, first vector step, length) triple until
    the batch is gathered from the buffers in one indexing operation at the end.
    """

    def __init__(self, env: gym.vector.VectorEnv, seed: int | None = None):
        self.env = env
        self.num_envs = env.num_envs
        self.obs_dim = observation_dim(env.single_observation_space)
        self._seed = seed
        cap = INITIAL_CAPACITY
        self._obs = np.zeros((cap, self.num_envs, self.obs_dim), np.float32)
        space = env.single_action_space
        self._act = np.zeros((cap, self.num_envs) + action_shape(space), action_dtype(space))
        self._bounds = (space.low, space.high) if isinstance(space, gym.spaces.Box) else None
        self._num_actions = int(space.n) if isinstance(space, gym.spaces.Discrete) else None
        self._rew = np.zeros((cap, self.num_envs), np.float64)
        self.total_vector_steps = 0
        self._first = None  # (observations, random state before them) of first_reset(), for the next batch

    def first_reset(self) -> None:
        """Take the first batch's reset now (the seeded one of a new run, or a restored run's next): an env whose
        ``reset()`` raises or returns NaN/Inf is named (UserCodeError) before anything else happens. The first
        batch starts from these observations instead of resetting again, so every number stays the same; until
        then :meth:`random_state` is the state before this reset. Does nothing once a batch was collected (the
        vector envs' bookkeeping is then another batch's)."""
        if self.total_vector_steps or self._first is not None:
            return
        before = self.random_state()
        self._first = (reset_envs(self.env, self._seed), before)
        self._seed = None

    # --- random state, for stopping and resuming exactly ------------------------------------------------------
    def random_state(self) -> dict:
        """Everything random the next batch depends on, JSON-serialisable: the seed still to apply on the
        first reset (or None) and the bit-generator state of every env generator."""
        if self._first is not None:
            return self._first[1]
        return {"pending_seed": self._seed,
                "generators": [_jsonable(g.bit_generator.state) for g in env_generators(self.env)]}

    def set_random_state(self, state: dict) -> None:
        """Continue from a :meth:`random_state`: the next batch draws what it would have drawn then."""
        self._first = None  # the next batch resets from the state given
        self._seed = state["pending_seed"]
        generators = env_generators(self.env)
        saved = state["generators"]
        if len(saved) != len(generators):
            raise ValueError(f"saved random state has {len(saved)} env generator(s), this env has {len(generators)}")
        for generator, value in zip(generators, saved):
            generator.bit_generator.state = _from_jsonable(value)

    def _grow(self) -> None:
        for name in ("_obs", "_act", "_rew"):
            old = getattr(self, name)
            new = np.zeros((2 * old.shape[0],) + old.shape[1:], old.dtype)
            new[:old.shape[0]] = old
            setattr(self, name, new)

    def collect(self, act_fn: ActFn, batch_size: int) -> PaddedBatch:
        """Reset every sub-env, then step until ``batch_size`` steps are done and no trajectory is in flight."""
        obs = self._reset()
        book = Trajectories(self.num_envs, batch_size)
        v = 0  # vector steps taken
        with nan_observations_named(self.env, book, lambda: obs):
            while book.more():
                if v == self._obs.shape[0]:
                    check_episode_lengths(self.env, v, book.first, book.recording, batch_size)
                    self._grow()
                actions = act_fn(obs)
                self._obs[v] = obs      # s_t, for every sub-env; rows of sub-envs not recording are never read
                self._act[v] = actions  # a_t, the raw sample
                obs, rew, terminated, truncated = self.step(self.env, actions)
                self._rew[v] = rew      # r_{t+1}
                self._after_step(v, obs)
                v += 1
                book.stepped(v, terminated, truncated)
        self.total_vector_steps += v
        return self._gather(book.ends, vector_steps=v, idle_steps=v * self.num_envs - book.recorded)

    def _reset(self) -> np.ndarray:
        """The batch's first observations: those :meth:`first_reset` took, or a reset of every sub-env now."""
        first, self._first = self._first, None
        obs = first[0] if first is not None else reset_envs(self.env, self._seed)
        self._seed = None  # seed once; later resets continue the env's own random stream
        return obs

    def step(self, env: gym.vector.VectorEnv, actions: np.ndarray) -> tuple:
        """(s_{t+1}, r_{t+1}, terminated, truncated) of one step of ``env`` with ``actions`` as the env gets them."""
        to_env = actions_to_env(actions, self._bounds)  # a NaN/Inf policy is named here, before the env runs
        try:
            obs, rew, terminated, truncated, _ = env.step(to_env)
        except USER_ERRORS as exc:  # noqa: BLE001 - the env's code failed: named in one line
            if stopped_by_signal(exc):
                raise
            check_actions(actions, self._num_actions)  # name a NaN/Inf policy rather than the env's own complaint
            raise step_failure(self.env, exc) from None
        return obs, rew, terminated, truncated

    def _after_step(self, v: int, next_obs: np.ndarray) -> None:
        """Called with s_{t+1} once vector step ``v`` is recorded. The collector keeps nothing of it (s_{t+1}
        is the next step's s_t); ``agents.reference.injected_bugs`` overrides this to store it with a_t instead."""

    def _gather(self, ends: list, vector_steps: int, idle_steps: int) -> PaddedBatch:
        """The trajectories listed in ``ends`` as a PaddedBatch, in the order they ended (then by sub-env).

        Every recorded step belongs to a trajectory that ended, so the idle steps are all the others.
        """
        if ends:
            env = np.concatenate([e[0] for e in ends])
            first = np.concatenate([e[1] for e in ends])
            lengths = np.concatenate([np.full(len(e[0]), e[2]) for e in ends]) - first
            terminated = np.concatenate([e[3] for e in ends]).astype(bool)
            truncated = np.concatenate([e[4] for e in ends]).astype(bool)
        else:
            env = first = lengths = np.zeros(0, np.int64)
            terminated = truncated = np.zeros(0, bool)
        t_max = int(lengths.max()) if len(lengths) else 0
        if vector_steps == self._obs.shape[0]:
            self._grow()
        for buffer in (self._obs, self._act, self._rew):
            buffer[vector_steps] = 0  # a row never written this batch: where the padding is read from
        real = np.arange(t_max)[None, :] < lengths[:, None]
        steps = np.where(real, first[:, None] + np.arange(t_max)[None, :], vector_steps)
        flat = (steps * self.num_envs + env[:, None]).ravel()  # one index per (trajectory, t) into rows x sub-envs
        obs, act, rew = (np.take(b.reshape((-1,) + b.shape[2:]), flat, axis=0).reshape(real.shape + b.shape[2:])
                         for b in (self._obs, self._act, self._rew))
        check_finite(self.env, obs, rew)
        return PaddedBatch(obs=obs, act=act, rew=rew, mask=real.astype(np.float32), lengths=lengths.astype(np.int64),
                           returns=rew.sum(axis=1), terminated=terminated, truncated=truncated,
                           vector_steps=vector_steps, idle_steps=idle_steps)


def actions_to_env(actions: np.ndarray, bounds: tuple | None) -> np.ndarray:
    """The actions as the env gets them: Box actions clipped to ``bounds`` (a copy), Discrete (``bounds`` None)
    as they are.

    A policy whose outputs are NaN or Inf samples Discrete actions outside the space or NaN Box actions.
    Box actions are checked here, before clipping would hide a NaN; Discrete ones only when the env step
    fails (:func:`check_actions`), so the hot loop pays nothing for them.
    """
    if bounds is None:
        return actions
    if not np.isfinite(actions).all():
        _invalid_actions(actions, "a NaN or Inf Box action")
    return np.clip(actions, *bounds)


def check_actions(actions: np.ndarray, num_actions: int | None) -> None:
    """A :class:`blocs.checks.CheckError` (reported as a NaN/Inf stop) if Discrete ``actions`` lie outside
    ``Discrete(num_actions)`` (None: a Box space), which is what a policy with NaN or Inf outputs samples."""
    if num_actions is not None and actions.size and (actions.min() < 0 or actions.max() >= num_actions):
        _invalid_actions(actions, f"an action outside Discrete({num_actions})")


def env_generators(env) -> list:
    """The env's random generators: one per sub-env of a sync vector env, else the vector env's own."""
    if hasattr(env, "envs"):
        return [sub.np_random for sub in env.envs]
    return [env.np_random]


def check_finite(env, obs: np.ndarray, rew: np.ndarray) -> None:
    """UserCodeError naming ``env`` when a padded batch's observations [N, T, D] or rewards [N, T] hold NaN or
    Inf (the padding is 0): the env broke its promise, and the numbers computed from them would say nothing.
    An observation at t = 0 came from the env's ``reset()``, every other one and every reward from ``step()``."""
    if np.isfinite(obs).all() and np.isfinite(rew).all():
        return
    bad = ~np.isfinite(obs).reshape(obs.shape[:2] + (-1,)).all(axis=2)
    if bad.any():
        raise non_finite_observations(env, bad, np.arange(bad.shape[1])[None, :] == 0, " of the batch")
    raise non_finite(env, "step()", "reward(s) of the batch", int(np.count_nonzero(~np.isfinite(rew))))


def non_finite_observations(env, bad: np.ndarray, from_reset: np.ndarray, where: str = ""):
    """The UserCodeError for ``env``'s observations that are NaN or Inf where ``bad`` says, named ``reset()``
    where ``from_reset`` (broadcast to ``bad``) says they came from a reset, ``step()`` elsewhere."""
    from_reset = np.broadcast_to(from_reset, bad.shape)
    calls = [call for call, rows in (("reset()", bad & from_reset), ("step()", bad & ~from_reset)) if rows.any()]
    return non_finite(env, " and ".join(calls), f"observation(s){where}", int(np.count_nonzero(bad)))


@contextlib.contextmanager
def nan_observations_named(env, book: "Trajectories", policy_input: Callable[[], np.ndarray]):
    """A failure that a NaN or Inf observation causes (the policy's NaN/Inf check, or its NaN actions and
    whatever the env then does with them) as ``env``'s broken promise when ``policy_input()``, the observations
    the policy was last fed, are not finite. Costs nothing while nothing fails."""
    try:
        yield
    except Exception as exc:  # noqa: BLE001 - re-raised unless the observations explain it
        if isinstance(exc, (CheckError, UserCodeError)) or numerics_tensor(str(exc)) is not None:
            obs = policy_input()
            bad = ~np.isfinite(obs).reshape(len(obs), -1).all(axis=1)
            if bad.any():
                raise non_finite_observations(env, bad, book.fresh) from None
        raise


class Trajectories:
    """The collector's bookkeeping: which sub-envs record, where their trajectories started, which ended.

    A trajectory starts only at a reset observation, and only while the steps recorded (those of the
    completed trajectories and of those in flight) are below the budget; once it is met no trajectory
    starts again, so collection ends when the last one in flight does. A sub-env whose step ended an
    episode takes the autoreset step next (never data), then starts a new trajectory if the budget allows.
    """

    def __init__(self, num_envs: int, batch_size: int):
        self.batch_size = batch_size
        self.recording = np.ones(num_envs, bool)       # this sub-env's current obs belongs to a recorded trajectory
        self.first = np.zeros(num_envs, np.int64)      # the vector step its current trajectory started at
        self.pending_reset = np.zeros(num_envs, bool)  # its next step is the autoreset transition
        # per vector step that ended trajectories: (sub-envs, first steps, end step, terminated, truncated)
        self.ends = []
        self.recorded = 0  # steps recorded: the completed trajectories' and those in flight
        self.in_flight = num_envs  # sub-envs recording
        self.fresh = np.ones(num_envs, bool)  # this sub-env's current obs is a reset observation

    def more(self) -> bool:
        """Whether another vector step is needed: a trajectory is in flight, or the budget is not met."""
        return bool(self.in_flight) or self.recorded < self.batch_size

    def stepped(self, v: int, terminated: np.ndarray, truncated: np.ndarray) -> None:
        """Vector step ``v - 1`` was taken (``v`` steps so far) and ended these sub-envs' episodes."""
        self.recorded += self.in_flight
        done = terminated | truncated
        finished = self.recording & done
        if finished.any():
            which = np.flatnonzero(finished)
            self.ends.append((which, self.first[which], v, terminated[which], truncated[which]))
            self.in_flight -= len(which)
            self.recording &= ~done
        # Sub-envs whose previous step ended an episode just took the autoreset step: their obs is a reset
        # observation now. They start a new trajectory while the batch still needs steps.
        pending = self.pending_reset
        if self.recorded < self.batch_size and pending.any():
            self.recording |= pending
            self.first[pending] = v
            self.in_flight += int(np.count_nonzero(pending))
        self.fresh, self.pending_reset = pending, done


EPISODE_CAP_FACTOR, EPISODE_CAP_MIN = 10, 10_000
"""A trajectory longer than max(10 x batch size, 10000) steps ends the collection: an env that never ends
its episodes (no termination, no time limit) would otherwise fill the memory without a word."""


CAP_RULE = f"max({EPISODE_CAP_FACTOR} x batch size, {EPISODE_CAP_MIN})"


def episode_step_cap(batch_size: int) -> int:
    return max(EPISODE_CAP_FACTOR * batch_size, EPISODE_CAP_MIN)


class EpisodeCap(NamedTuple):
    """The cap of an episode played one step at a time (``experiments.play``, the episodes a run records)."""

    who: str
    """How the env is named: ``env 'Id-v0'``."""
    steps: int
    rule: str
    """How ``steps`` is set."""

    @classmethod
    def of(cls, env_id: str, batch_size: int) -> "EpisodeCap":
        """The env's registered ``max_episode_steps`` (its time limit ends the episode there), else the
        collector's cap for the run's ``batch_size``."""
        name = resolve_env_id(env_id)
        limit = gym.spec(name).max_episode_steps
        if limit is not None:
            return cls(f"env {name!r}", int(limit), "its max_episode_steps")
        return cls(f"env {name!r}", episode_step_cap(batch_size), CAP_RULE.replace("batch", "the run's batch"))

    def check(self, length: int, done: bool) -> None:
        """UserCodeError naming the env when an episode of ``length`` steps that has not ended is at the cap."""
        if not done and length >= self.steps:
            raise never_ending(self.who, length, self.steps, self.rule)


def never_ending(who: str, steps: int, cap: int, rule: str = CAP_RULE):
    """The UserCodeError for ``who`` (``env 'Id-v0'``) whose episode ran ``steps`` steps, past ``cap``."""
    from blocs.errors import UserCodeError

    return UserCodeError(f"{who}: an episode ran {steps} steps without ending, past the cap of {cap} ({rule}); "
                         f"register the env with max_episode_steps, or wrap it in gymnasium.wrappers.TimeLimit")


def check_episode_lengths(env, v: int, first: np.ndarray, recording: np.ndarray, batch_size: int) -> None:
    """UserCodeError naming the env when a trajectory in flight at vector step ``v`` is past the cap (called
    as the buffers grow, so a trajectory is stopped by twice the cap)."""
    if recording.any() and v - int(first[recording].min()) > episode_step_cap(batch_size):
        raise never_ending(env_label(env), v - int(first[recording].min()), episode_step_cap(batch_size))


def _invalid_actions(actions: np.ndarray, what: str) -> None:
    from blocs.checks import FINITE, CheckError

    raise CheckError("policy/sampled actions", FINITE, f"{what} ({actions.ravel()[:4].tolist()}...): the policy's "
                     f"outputs are NaN or Inf")


def _jsonable(value):
    """A bit-generator state with its numpy arrays (MT19937 keys) as tagged lists, for JSON."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return {"__ndarray__": value.tolist(), "dtype": str(value.dtype)}
    if isinstance(value, np.integer):
        return int(value)
    return value


def _from_jsonable(value):
    if isinstance(value, dict):
        if "__ndarray__" in value:
            return np.array(value["__ndarray__"], dtype=value["dtype"])
        return {k: _from_jsonable(v) for k, v in value.items()}
    return value
