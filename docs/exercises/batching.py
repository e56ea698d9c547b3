"""Exercise: pad a batch of trajectories of unequal length, with a mask (the essay's padded batch).

Copy this file to my_batching.py in the folder you work in (the repository's root, say),
fill in the function, and check it from there:

    python -m experiments.bisect --exercise batching=my_batching:batching

Contract
--------
batching(trajectories, obs_dim) -> batch

- trajectories: a list of N trajectories, each (obs [L, obs_dim], act [L], rew [L], terminated, truncated)
  with its own length L >= 1.
- batch: any object with the numpy arrays
    obs  [N, T, obs_dim] float32
    act  [N, T]          integers
    rew  [N, T]          floats
    mask [N, T]          float32
  where T is the longest L. Row i holds trajectory i's steps from its start (t = 0 in column 0), then
  zeros; mask is 1 on those real steps and 0 on the padding, so that the steps and the mask line up.

A namedtuple or a small class with those four attributes will do.
"""
from typing import NamedTuple

import numpy as np


class Batch(NamedTuple):
    obs: np.ndarray
    act: np.ndarray
    rew: np.ndarray
    mask: np.ndarray


def batching(trajectories, obs_dim: int) -> Batch:
    raise NotImplementedError("zero-padded obs, act, rew and a mask of the real steps")
