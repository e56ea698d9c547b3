"""Named placeholders in scope ``inputs``, made from gymnasium spaces, and the one feed helper."""
from __future__ import annotations

from typing import NamedTuple

import gymnasium as gym
import numpy as np

from blocs.batch import PaddedBatch
from blocs.envs import action_shape, is_discrete, observation_dim
from blocs.tf1 import tf, tf1


class Inputs(NamedTuple):
    """The graph's inputs. ``feed`` maps a batch onto them by field name, never by position."""

    obs: tf.Tensor
    """[N, T, obs_dim] float32."""
    act: tf.Tensor
    """[N, T] int32 for Discrete actions, [N, T, act_dim] float32 for 1-D Box actions."""
    q_values: tf.Tensor
    """[N, T] float32: the weight of each log-probability (reward-to-go, return, minus a baseline)."""
    mask: tf.Tensor
    """[N, T] float32: 1 on real steps, 0 on padding."""
    sample_seed: tf.Tensor
    """[2] int64: seed of the stateless action sampler (run seed, call counter)."""

    def feed(self, batch: PaddedBatch, weights: np.ndarray) -> dict:
        return {self.obs: batch.obs, self.act: batch.act, self.q_values: weights, self.mask: batch.mask}


def make_inputs(observation_space: gym.spaces.Box, action_space: gym.Space) -> Inputs:
    """Placeholders shaped from the single-env spaces of a vector env (Discrete or 1-D Box actions)."""
    act_dtype = tf.int32 if is_discrete(action_space) else tf.float32
    with tf1.name_scope("inputs"):
        return Inputs(
            obs=tf1.placeholder(tf.float32, [None, None, observation_dim(observation_space)], name="obs"),
            act=tf1.placeholder(act_dtype, [None, None, *action_shape(action_space)], name="act"),
            q_values=tf1.placeholder(tf.float32, [None, None], name="q_values"),
            mask=tf1.placeholder(tf.float32, [None, None], name="mask"),
            sample_seed=tf1.placeholder(tf.int64, [2], name="sample_seed"),
        )
