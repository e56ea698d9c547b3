"""Random padded batches (observations, actions, weights, mask) for the tests of the loss and its gradient."""
import numpy as np


def random_batch_arrays(rng, lengths, t_max, obs_dim=4):
    n = len(lengths)
    mask = (np.arange(t_max)[None, :] < np.asarray(lengths)[:, None]).astype(np.float32)
    obs = rng.normal(size=(n, t_max, obs_dim)).astype(np.float32)
    act = rng.integers(0, 2, size=(n, t_max)).astype(np.int32)
    w = rng.normal(size=(n, t_max)).astype(np.float32)
    return obs, act, w, mask
