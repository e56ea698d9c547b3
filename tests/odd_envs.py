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


class BlockingRenderEnv(gym.Env):
    """A CartPole whose ``render()`` never returns from its second filmed episode on: a renderer that stops
    answering (the films of a recording run are made in a process of their own, one env for all of them, which
    first probes one frame after a reset: that reset is not a filmed episode)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, render_mode=None):
        from gymnasium.envs.classic_control import CartPoleEnv

        self.inner = CartPoleEnv(render_mode=render_mode)
        self.observation_space, self.action_space = self.inner.observation_space, self.inner.action_space
        self.render_mode = render_mode
        self.episodes = 0

    def reset(self, *, seed=None, options=None):
        self.episodes += 1
        return self.inner.reset(seed=seed, options=options)

    def step(self, action):
        return self.inner.step(action)

    def render(self):
        if self.episodes >= 3:
            import time

            time.sleep(3600)
        return self.inner.render()


gym.register("BlockingRender-v0", entry_point=BlockingRenderEnv, max_episode_steps=200)
