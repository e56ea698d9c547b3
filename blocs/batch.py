"""The data container that flows from the collector to the returns, the baseline and the update."""
from __future__ import annotations

import dataclasses

import numpy as np

from blocs import checks


@dataclasses.dataclass(frozen=True)
class PaddedBatch:
    """N complete trajectories padded to the longest, T. Row i holds trajectory i from its reset observation.

    ``mask[i, t]`` is 1 for a real step (t < lengths[i]) and 0 for padding; padding is zero in every array.
    """

    obs: np.ndarray
    """[N, T, obs_dim] float32: s_t, the observation the action a_t was chosen from."""
    act: np.ndarray
    """[N, T] int32 (Discrete) or [N, T, act_dim] float32 (Box, the raw sample before clipping): a_t."""
    rew: np.ndarray
    """[N, T] float64: r_{t+1}, the reward that followed a_t."""
    mask: np.ndarray
    """[N, T] float32: 1 on real steps, 0 on padding."""
    lengths: np.ndarray
    """[N] int64: steps in each trajectory."""
    returns: np.ndarray
    """[N] float64: undiscounted sum of rewards of each trajectory."""
    terminated: np.ndarray
    """[N] bool: the trajectory ended in a terminal state."""
    truncated: np.ndarray
    """[N] bool: the trajectory was cut by a time limit (not terminal)."""
    vector_steps: int = 0
    """Vector-env steps taken to collect the batch."""
    idle_steps: int = 0
    """Sub-env steps that did not enter the batch (autoreset steps and sub-envs waiting for the others)."""

    @property
    def num_trajectories(self) -> int:
        return int(self.lengths.shape[0])

    @property
    def env_steps(self) -> int:
        return int(self.lengths.sum())

    def check(self) -> None:
        """The batch contract (:func:`blocs.checks.padded_batch`); raises ``CheckError`` saying what came."""
        checks.padded_batch(self)


def pad_trajectories(trajectories, obs_dim: int, vector_steps: int = 0, idle_steps: int = 0,
                     act_shape: tuple = (), act_dtype=np.int32) -> PaddedBatch:
    """Pack a list of ``(obs[L, obs_dim], act[L, *act_shape], rew[L], terminated, truncated)`` into a PaddedBatch."""
    n = len(trajectories)
    lengths = np.array([len(tr[1]) for tr in trajectories], dtype=np.int64)
    t_max = int(lengths.max()) if n else 0
    obs = np.zeros((n, t_max, obs_dim), np.float32)
    act = np.zeros((n, t_max) + tuple(act_shape), act_dtype)
    rew = np.zeros((n, t_max), np.float64)
    for i, (o, a, r, _, _) in enumerate(trajectories):
        length = lengths[i]
        obs[i, :length] = o
        act[i, :length] = a
        rew[i, :length] = r
    mask = (np.arange(t_max)[None, :] < lengths[:, None]).astype(np.float32)
    return PaddedBatch(
        obs=obs, act=act, rew=rew, mask=mask, lengths=lengths, returns=rew.sum(axis=1),
        terminated=np.array([tr[3] for tr in trajectories], bool),
        truncated=np.array([tr[4] for tr in trajectories], bool),
        vector_steps=vector_steps, idle_steps=idle_steps)
