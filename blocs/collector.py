"""Collect complete trajectories from a gymnasium vector env into a PaddedBatch.

The hot loop does one policy call and one vector step per iteration and never loops over sub-envs in
Python: it writes whole rows of time-major buffers, and the batch is gathered from them once, at the end.
"""
from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np

from blocs.batch import PaddedBatch
from blocs.envs import action_dtype, action_shape, env_failure, observation_dim
from blocs.errors import USER_ERRORS, stopped_by_signal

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

    # --- random state, for stopping and resuming exactly ------------------------------------------------------
    def _generators(self) -> list:
        """The env's random generators: one per sub-env of a sync vector env, else the vector env's own."""
        if hasattr(self.env, "envs"):
            return [sub.np_random for sub in self.env.envs]
        return [self.env.np_random]

    def random_state(self) -> dict:
        """Everything random the next batch depends on, JSON-serialisable: the seed still to apply on the
        first reset (or None) and the bit-generator state of every env generator."""
        return {"pending_seed": self._seed,
                "generators": [_jsonable(g.bit_generator.state) for g in self._generators()]}

    def set_random_state(self, state: dict) -> None:
        """Continue from a :meth:`random_state`: the next batch draws what it would have drawn then."""
        self._seed = state["pending_seed"]
        generators = self._generators()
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
        obs = reset_envs(self.env, self._seed)
        self._seed = None  # seed once; later resets continue the env's own random stream
        book = Trajectories(self.num_envs, batch_size)
        v = 0  # vector steps taken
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

    def step(self, env: gym.vector.VectorEnv, actions: np.ndarray) -> tuple:
        """(s_{t+1}, r_{t+1}, terminated, truncated) of one step of ``env`` with ``actions`` as the env gets them."""
        try:
            obs, rew, terminated, truncated, _ = env.step(self.to_env(actions))
        except USER_ERRORS as exc:  # noqa: BLE001 - the env's code failed: named in one line
            if stopped_by_signal(exc):
                raise
            self.check_actions(actions)  # name a NaN/Inf policy rather than the env's own complaint
            raise env_failure(self.env, "step()", exc) from None
        return obs, rew, terminated, truncated

    def _after_step(self, v: int, next_obs: np.ndarray) -> None:
        """Called with s_{t+1} once vector step ``v`` is recorded. The collector keeps nothing of it (s_{t+1}
        is the next step's s_t); ``agents.injected_bugs`` overrides this to store it with a_t instead."""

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
        return PaddedBatch(obs=obs, act=act, rew=rew, mask=real.astype(np.float32), lengths=lengths.astype(np.int64),
                           returns=rew.sum(axis=1), terminated=terminated, truncated=truncated,
                           vector_steps=vector_steps, idle_steps=idle_steps)

    def to_env(self, actions: np.ndarray) -> np.ndarray:
        """The actions as the env gets them: Box actions clipped to the bounds (a copy), Discrete as they are.

        A policy whose outputs are NaN or Inf samples Discrete actions outside the space or NaN Box actions.
        Box actions are checked here, before clipping would hide a NaN; Discrete ones only when the env step
        fails (:meth:`check_actions`), so the hot loop pays nothing for them.
        """
        if self._bounds is None:
            return actions
        if not np.isfinite(actions).all():
            _invalid_actions(actions, "a NaN or Inf Box action")
        return np.clip(actions, *self._bounds)

    def check_actions(self, actions: np.ndarray) -> None:
        """A :class:`blocs.checks.CheckError` (reported as a NaN/Inf stop) if Discrete ``actions`` lie outside
        the space, which is what a policy with NaN or Inf outputs samples."""
        if self._num_actions is not None and actions.size and (actions.min() < 0
                                                               or actions.max() >= self._num_actions):
            _invalid_actions(actions, f"an action outside Discrete({self._num_actions})")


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
        self.ends = []  # per vector step that ended trajectories: (sub-envs, first steps, end step, terminated, truncated)
        self.recorded = 0  # steps recorded: the completed trajectories' and those in flight
        self.in_flight = num_envs  # sub-envs recording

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
        self.pending_reset = done


def reset_envs(env, seed) -> np.ndarray:
    """``env.reset(seed=seed)``'s observations; a failure of the env's code as one line naming it."""
    try:
        return env.reset(seed=seed)[0]
    except USER_ERRORS as exc:  # noqa: BLE001 - the env's code failed: named in one line
        raise env_failure(env, "reset()", exc) from None


EPISODE_CAP_FACTOR, EPISODE_CAP_MIN = 10, 10_000
"""A trajectory longer than max(10 x batch size, 10000) steps ends the collection: an env that never ends
its episodes (no termination, no time limit) would otherwise fill the memory without a word."""


def episode_step_cap(batch_size: int) -> int:
    return max(EPISODE_CAP_FACTOR * batch_size, EPISODE_CAP_MIN)


def check_episode_lengths(env, v: int, first: np.ndarray, recording: np.ndarray, batch_size: int) -> None:
    """UserCodeError naming the env when a trajectory in flight at vector step ``v`` is past the cap (called
    as the buffers grow, so a trajectory is stopped by twice the cap)."""
    if not recording.any() or v - int(first[recording].min()) <= episode_step_cap(batch_size):
        return
    from blocs.errors import UserCodeError

    spec = getattr(env, "spec", None)
    raise UserCodeError(f"env {getattr(spec, 'id', None) or type(env).__name__!r}: an episode ran "
                        f"{v - int(first[recording].min())} steps without ending, past the cap of "
                        f"{episode_step_cap(batch_size)} (max({EPISODE_CAP_FACTOR} x batch size, {EPISODE_CAP_MIN})); "
                        f"register the env with max_episode_steps, or wrap it in gymnasium.wrappers.TimeLimit")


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
