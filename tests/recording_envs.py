"""Envs for the recordings' failures, registered on import (``tests.recording_envs:ID``).

``Filmed-v0`` is CartPole-v0 (a time limit of 200) rendering ``rgb_array``; ``FilmedNoLimit-v0`` the same
without the time limit. The variable :data:`FAULT` of the process environment (read at every call, so a
spawned rendering process sees what its parent had when it started it) makes one thing fail:

- ``slow-render``: each frame takes half a second to render (films that are not written before a kill);
- ``render-raises``: ``render()`` raises in a recorded episode (a renderer that fails while it films; the
  frame the renderer probes at its start, after a reset with seed 0, is drawn);
- ``recorded-step-raises`` / ``recorded-never-ends``: in the episodes reset with a seed of 2**32 or more
  (those a run records; the training's own resets use the run's seed, or none) ``step()`` raises, or the
  episode never ends;
- ``recorded-nan``: in those episodes the observations are NaN;
- ``render-interrupts``: ``render()`` raises KeyboardInterrupt itself in a recorded episode (no signal: the
  code's own raise);
- ``close-raises``: ``close()`` raises;
- ``render-none`` / ``render-five-channels``: ``render()`` returns None, or frames of 5 channels;
- ``inner-without-mode``: the CartPole inside is made without the render mode (a wrapper that does not pass it
  on): its ``render()`` returns None, with gymnasium's warning that no render mode was given;
- ``fps-zero`` / ``fps-string``: the metadata's ``render_fps`` is 0, or a string.
"""
from __future__ import annotations

import os
import time

import gymnasium as gym
import numpy as np

FAULT = "RECORDING_ENVS_FAULT"
RECORDED_SEEDS = 2 ** 32


def fault() -> str:
    return os.environ.get(FAULT, "")


class FilmedEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, render_mode=None):
        from gymnasium.envs.classic_control import CartPoleEnv

        self.inner = gym.make("CartPole-v0").unwrapped if fault() == "inner-without-mode" else \
            CartPoleEnv(render_mode=render_mode)
        fps = {"fps-zero": 0, "fps-string": "fast"}.get(fault(), 50)
        self.metadata = {**FilmedEnv.metadata, "render_fps": fps}
        self.observation_space, self.action_space = self.inner.observation_space, self.inner.action_space
        self.render_mode = render_mode
        self.recorded = False
        self.obs = None

    def reset(self, *, seed=None, options=None):
        self.recorded = seed is not None and seed >= RECORDED_SEEDS
        self.obs, info = self.inner.reset(seed=seed, options=options)
        return self.obs, info

    def step(self, action):
        if self.recorded and fault() == "recorded-step-raises":
            raise RuntimeError("the simulator crashed")
        if self.recorded and fault() == "recorded-never-ends":
            return self.obs.copy(), 1.0, False, False, {}
        self.obs, reward, terminated, truncated, info = self.inner.step(action)
        if self.recorded and fault() == "recorded-nan":
            return self.obs * float("nan"), reward, terminated, truncated, info
        return self.obs, reward, terminated, truncated, info

    def render(self):
        if self.recorded and fault() == "render-raises":
            raise RuntimeError("the renderer crashed")
        if self.recorded and fault() == "render-interrupts":
            raise KeyboardInterrupt("the renderer raised it")
        if fault() == "render-none":
            return None
        if fault() == "render-five-channels":
            return np.zeros((8, 8, 5), np.uint8)
        if fault() == "slow-render":
            time.sleep(0.5)
        return self.inner.render()

    def close(self):
        self.inner.close()
        if fault() == "close-raises":
            raise RuntimeError("the simulator did not shut down")


if "Filmed-v0" not in gym.registry:
    gym.register("Filmed-v0", entry_point=FilmedEnv, max_episode_steps=200)
    gym.register("FilmedNoLimit-v0", entry_point=FilmedEnv)
