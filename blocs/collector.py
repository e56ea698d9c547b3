"""Collect complete trajectories from a gymnasium vector env into a PaddedBatch.

The hot loop does one policy call and one vector step per iteration and never loops over sub-envs in
Python; per-sub-env Python work happens only when a trajectory ends.
"""
from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np

from blocs.batch import PaddedBatch, pad_trajectories
from blocs.envs import action_dtype, action_shape, observation_dim

ActFn = Callable[[np.ndarray], np.ndarray]

INITIAL_CAPACITY = 256
"""Steps preallocated per sub-env before the buffers grow (doubling)."""


class Collector:
    """Runs a policy on a vector env and returns batches of complete trajectories.

    Rules, each one a silent error when broken:
    - s_t is stored with the a_t chosen from it and the reward r_{t+1} that followed;
    - the step after an episode end (next-step autoreset: action ignored, reward 0) is never data;
    - a trajectory starts only at a reset observation, and only while the steps completed plus the steps
      in progress are below ``batch_size``; every started trajectory runs to its end and is used;
    - for a Box action space the stored action is the raw sample the log-prob is computed on; only the
      copy handed to the env is clipped to the action bounds.
    """

    def __init__(self, env: gym.vector.VectorEnv, seed: int | None = None):
        self.env = env
        self.num_envs = env.num_envs
        self.obs_dim = observation_dim(env.single_observation_space)
        self._seed = seed
        cap = INITIAL_CAPACITY
        self._obs = np.zeros((self.num_envs, cap, self.obs_dim), np.float32)
        space = env.single_action_space
        self._act = np.zeros((self.num_envs, cap) + action_shape(space), action_dtype(space))
        self._bounds = (space.low, space.high) if isinstance(space, gym.spaces.Box) else None
        self._rew = np.zeros((self.num_envs, cap), np.float64)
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
        cap = self._act.shape[1] * 2
        for name in ("_obs", "_act", "_rew"):
            old = getattr(self, name)
            new = np.zeros((old.shape[0], cap) + old.shape[2:], old.dtype)
            new[:, :old.shape[1]] = old
            setattr(self, name, new)

    def collect(self, act_fn: ActFn, batch_size: int) -> PaddedBatch:
        """Reset every sub-env, then step until ``batch_size`` steps are done and no trajectory is in flight."""
        obs, _ = self.env.reset(seed=self._seed)
        self._seed = None  # seed once; later resets continue the env's own random stream
        n = self.num_envs
        envs = np.arange(n)
        recording = np.ones(n, bool)       # this sub-env's current obs belongs to a recorded trajectory
        t = np.zeros(n, np.int64)          # steps recorded in its current trajectory
        pending_reset = np.zeros(n, bool)  # its next step is the autoreset transition
        completed = []
        completed_steps = 0
        vector_steps = idle_steps = 0
        # Once the budget is met no trajectory starts again, so the loop ends when the last one in flight does.
        # Until then a sub-env that just ended an episode restarts after its autoreset step.
        while recording.any() or completed_steps < batch_size:
            if int(t.max()) >= self._act.shape[1]:
                self._grow()
            actions = act_fn(obs)
            idx = envs[recording]
            ti = t[idx]
            self._obs[idx, ti] = obs[idx]
            self._act[idx, ti] = actions[idx]
            obs, rew, terminated, truncated, _ = self.env.step(self.to_env(actions))
            vector_steps += 1
            self._rew[idx, ti] = rew[idx]
            t[idx] += 1
            idle_steps += n - len(idx)
            # Sub-envs whose previous step ended an episode just took the autoreset step: obs is a reset
            # observation now. They start a new trajectory while the batch still needs steps.
            restart = envs[pending_reset]
            done = terminated | truncated
            for e in envs[recording & done]:
                length = int(t[e])
                completed.append((self._obs[e, :length].copy(), self._act[e, :length].copy(),
                                  self._rew[e, :length].copy(), bool(terminated[e]), bool(truncated[e])))
                completed_steps += length
            recording &= ~done
            pending_reset = done
            if len(restart) and completed_steps + int(t[recording].sum()) < batch_size:
                recording[restart] = True
                t[restart] = 0
        self.total_vector_steps += vector_steps
        return pad_trajectories(completed, self.obs_dim, vector_steps=vector_steps, idle_steps=idle_steps,
                                act_shape=self._act.shape[2:], act_dtype=self._act.dtype)

    def to_env(self, actions: np.ndarray) -> np.ndarray:
        """The actions as the env gets them: Box actions clipped to the bounds (a copy), Discrete as they are."""
        if self._bounds is None:
            return actions
        return np.clip(actions, *self._bounds)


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
