"""Exercise: the reward-to-go (the essay's Algorithm 2, step 3).

Copy this file to my_returns.py in the folder you work in (the repository's root, say),
fill in the function, and check it from there:

    python -m experiments.bisect --exercise returns=my_returns:returns

Contract
--------
returns(rew, mask, gamma) -> weights

- rew:  numpy float array [N, T], the reward r_t that followed the action a_t of trajectory i. Padding
        (where mask is 0) may hold anything: do not let it leak into a real step.
- mask: numpy float32 array [N, T], 1 on the real steps of trajectory i (its first L_i steps), 0 after.
- gamma: the discount, in (0, 1].
- weights: numpy float array [N, T] with Q_t = r_t + gamma * r_(t+1) + gamma^2 * r_(t+2) + ... up to the
  end of the trajectory on every real step, and 0 on padding.

For rew [1, 0, 2] and gamma 0.5 the answer is [1.5, 1, 2].
"""
import numpy as np


def returns(rew: np.ndarray, mask: np.ndarray, gamma: float) -> np.ndarray:
    raise NotImplementedError("the reward-to-go of every real step, 0 on padding")
