"""Weights of log pi(a_t|s_t): reward-to-go and full-trajectory return, vectorised over padded [N, T] arrays."""
from __future__ import annotations

import numpy as np


def reward_to_go(rew: np.ndarray, mask: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """$\\hat{Q}_{i,t} = \\sum_{t' \\ge t} \\gamma^{t'-t} r_{i,t'}$ on real steps, 0 on padding.

    Computed by the backward recursion $\\hat{Q}_{i,t} = r_{i,t} + \\gamma \\hat{Q}_{i,t+1}$: one numpy operation
    per time step over all $N$ trajectories ($O(NT)$), so integer rewards stay exact and no power of $\\gamma$
    underflows.
    """
    rew = np.asarray(rew, dtype=np.float64) * mask
    out = np.zeros_like(rew)
    if rew.shape[1] == 0:
        return out
    if gamma == 1.0:
        # Reverse cumulative sum: the same recursion, done by numpy in one call.
        out = np.cumsum(rew[:, ::-1], axis=1)[:, ::-1]
    else:
        out[:, -1] = rew[:, -1]
        for t in range(rew.shape[1] - 2, -1, -1):
            out[:, t] = rew[:, t] + gamma * out[:, t + 1]
    return out * mask


def full_return(rew: np.ndarray, mask: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """$r(\\tau_i) = \\sum_t \\gamma^t r_{i,t}$, the same value on every real step of trajectory $i$, 0 on padding."""
    totals = reward_to_go(rew, mask, gamma)[:, :1] if np.shape(rew)[1] else np.zeros((np.shape(rew)[0], 1))
    return totals * mask


def weights(rew: np.ndarray, mask: np.ndarray, gamma: float, use_reward_to_go: bool) -> np.ndarray:
    """The essay's two estimators behind one call: reward-to-go (Algorithm 2) or full return (Algorithm 1)."""
    fn = reward_to_go if use_reward_to_go else full_return
    return fn(rew, mask, gamma)
