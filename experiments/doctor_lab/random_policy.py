"""The return of the env's random policy, measured by the doctor itself: the level a run must beat to have
learned anything."""
from __future__ import annotations

import dataclasses

import numpy as np

EPISODES = 20
"""Episodes of uniformly random actions; on CartPole-v0 their mean is 22 +- 2 (standard error)."""
MAX_STEPS = 20_000
"""At most this many steps in all, so an env of very long episodes is still measured in about a second."""


@dataclasses.dataclass(frozen=True)
class RandomReturn:
    mean: float
    std: float
    episodes: int

    def text(self) -> str:
        return f"{self.mean:.1f} (random actions, {self.episodes} episodes)"


def measure(env_id: str, seed: int = 0, episodes: int = EPISODES) -> RandomReturn:
    """Mean and spread of the return of ``episodes`` episodes of random actions on ``env_id``."""
    from blocs.envs import make_env

    env = make_env(env_id)
    returns, steps = [], 0
    try:
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        total = 0.0
        while len(returns) < episodes and steps < MAX_STEPS:
            obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += float(reward)
            steps += 1
            if terminated or truncated:
                returns.append(total)
                total = 0.0
                env.reset()
        if not returns:
            returns.append(total)  # one unfinished episode: its return so far
    finally:
        env.close()
    return RandomReturn(float(np.mean(returns)), float(np.std(returns)), len(returns))
