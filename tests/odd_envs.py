"""Envs a user might write whose spaces the agent cannot handle; registered on import (``tests.odd_envs:ID``)."""
import gymnasium as gym
import numpy as np


class EmptyObservationEnv(gym.Env):
    """A Box observation of shape (0,): nothing to feed the policy."""

    def __init__(self, obs_dim=0, act_dim=None):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(obs_dim,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(2) if act_dim is None else \
            gym.spaces.Box(-1.0, 1.0, shape=(act_dim,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action):
        return np.zeros(self.observation_space.shape, np.float32), 1.0, True, False, {}


if "EmptyObservation-v0" not in gym.registry:
    gym.register("EmptyObservation-v0", entry_point=EmptyObservationEnv)
    gym.register("EmptyAction-v0", entry_point=EmptyObservationEnv, kwargs={"obs_dim": 2, "act_dim": 0})
