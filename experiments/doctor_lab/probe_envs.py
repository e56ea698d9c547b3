"""The probe ladder's tiny environments, registered on import (ids ``experiments.doctor_lab.probe_envs:ID``).

Each isolates one capability of a policy-gradient implementation, so that the first one an implementation
cannot learn names what is broken (docs/doctor.md, "The probe ladder"):

- ``ProbeOneAction-v0``: one step, a constant observation, action 1 pays 1 and action 0 pays 0. Only the sign
  of the loss and the log-probability of the action taken have to be right.
- ``ProbeObsAction-v0``: one step; the observation is a cue of -1 or +1 and the action that pays is the one
  the cue names. The observation stored with an action must be the one it was chosen on; the observation
  after the step is all zeros, so the s_{t+1} of the essay's silent bug carries nothing.
- ``ProbeDelayed-v0``: five steps; the cue is shown at the first step only, the action taken there decides
  the one reward, paid at the last step. The credit must travel back: returns, reward-to-go, discounting.
- ``ProbeSurvive-v0``: a cue of 0 or 1 at every step, the other action earns 1 and the episode goes on, the
  wrong one earns 1 and ends it, at most eight steps (CartPole in miniature). Episodes of every length share
  a batch, what is learned is carried by their lengths alone, and an observation of zeros is a real cue:
  padding counted as steps, or steps shifted onto the padding, teach the wrong action.
- ``ProbeContinuous-v0``: one step, a cue in [-1, 1], a one-dimensional action paid minus its squared
  distance to the cue: the Gaussian policy's log-probability and sampling.
- ``ProbeSurvive1e3-v0``: ``ProbeSurvive-v0`` with every reward multiplied by 1e3: what normalisation, a
  baseline and the optimizer should absorb.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

MODULE = "experiments.doctor_lab.probe_envs"


def env_id(name: str) -> str:
    """The id that imports this module first: ``experiments.doctor_lab.probe_envs:NAME``."""
    return f"{MODULE}:{name}"


class _Probe(gym.Env):
    """A few steps of cues; subclasses say what an observation shows and what an action earns."""

    observation_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self):
        self._t, self._cue = 0, 0.0

    def _draw(self) -> float:
        return float(self.np_random.choice((-1.0, 1.0)))

    def _obs(self, value: float) -> np.ndarray:
        return np.array([value], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t, self._cue = 0, self._draw()
        return self._obs(self._cue), {}

    def _paid(self, action) -> bool:
        return (int(action) == 1) == (self._cue > 0)


class OneAction(_Probe):
    def _draw(self) -> float:
        return 1.0  # the observation never changes: only the action matters

    def step(self, action):
        return self._obs(0.0), float(int(action) == 1), True, False, {}


class ObsAction(_Probe):
    def step(self, action):
        return self._obs(0.0), float(self._paid(action)), True, False, {}


class Delayed(_Probe):
    LENGTH = 5

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        self._won = False
        return obs, info

    def step(self, action):
        if self._t == 0:
            self._won = self._paid(action)
        self._t += 1
        done = self._t >= self.LENGTH
        reward = float(self._won) if done else 0.0
        return self._obs(0.0), reward, done, False, {}  # the cue is not shown again


class Survive(_Probe):
    """The cue is 0 or 1 and the action that pays is the other one: an observation of zeros is a real one here,
    and action 0 is wrong for it, so zero padding taken for steps (or steps moved onto it) teaches the wrong
    action. The observation after the last step is 0.5, which is no cue."""

    LENGTH = 8

    def __init__(self, scale: float = 1.0):
        super().__init__()
        self.scale = scale

    def _draw(self) -> float:
        return float(self.np_random.integers(0, 2))

    def _paid(self, action) -> bool:
        return int(action) == 1 - int(self._cue)

    def step(self, action):
        paid = self._paid(action)
        self._t += 1
        done = not paid or self._t >= self.LENGTH
        self._cue = 0.5 if done else self._draw()
        return self._obs(self._cue), self.scale, done, False, {}


class Continuous(gym.Env):
    observation_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    action_space = gym.spaces.Box(-2.0, 2.0, shape=(1,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._cue = float(self.np_random.uniform(-1.0, 1.0))
        return np.array([self._cue], dtype=np.float32), {}

    def step(self, action):
        reward = -float((float(np.asarray(action).ravel()[0]) - self._cue) ** 2)
        return np.zeros(1, dtype=np.float32), reward, True, False, {}


ENVS = {"ProbeOneAction-v0": (OneAction, {}), "ProbeObsAction-v0": (ObsAction, {}),
        "ProbeDelayed-v0": (Delayed, {}), "ProbeSurvive-v0": (Survive, {}),
        "ProbeContinuous-v0": (Continuous, {}), "ProbeSurvive1e3-v0": (Survive, {"scale": 1e3})}

for _name, (_entry, _kwargs) in ENVS.items():
    if _name not in gym.registry:
        gym.register(_name, entry_point=_entry, kwargs=_kwargs)
