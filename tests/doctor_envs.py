"""Envs for the doctor's corpus of faults, registered on import (``tests.doctor_envs:ID``)."""
import gymnasium as gym
import numpy as np


class NoSignalEnv(gym.Env):
    """Twenty steps of noise: the reward is a coin flip that ignores the action, so no policy beats another."""

    LENGTH = 20

    def __init__(self):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self._t = 0

    def _obs(self):
        return self.np_random.uniform(-1, 1, size=4).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        self._t += 1
        reward = float(self.np_random.integers(0, 2))  # ignores the action
        return self._obs(), reward, self._t >= self.LENGTH, False, {}


class ScaledReward(gym.Wrapper):
    """CartPole-v0 with every reward multiplied by ``scale``."""

    def __init__(self, scale: float):
        super().__init__(gym.make("CartPole-v0"))
        self.scale = scale

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward * self.scale, terminated, truncated, info


class NanAfter(gym.Wrapper):
    """CartPole-v0 whose reward turns NaN after ``steps`` steps of this instance: a numerics stop mid-run."""

    def __init__(self, steps: int):
        super().__init__(gym.make("CartPole-v0"))
        self.left = steps

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.left -= 1
        return obs, (float("nan") if self.left < 0 else reward), terminated, truncated, info


def _scaled(scale):
    return ScaledReward(scale)


if "DoctorNoSignal-v0" not in gym.registry:
    gym.register("DoctorNoSignal-v0", entry_point=NoSignalEnv)
    gym.register("DoctorCartPole1e3-v0", entry_point=ScaledReward, kwargs={"scale": 1e3})
    gym.register("DoctorCartPole1e4-v0", entry_point=ScaledReward, kwargs={"scale": 1e4})
    gym.register("DoctorCartPoleNan-v0", entry_point=NanAfter, kwargs={"steps": 1500})
