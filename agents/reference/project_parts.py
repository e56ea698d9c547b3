"""The project's blocs behind the part signatures of :mod:`agents.reference`, for ``experiments.bisect``.

Where a bloc already has the reference's signature it is used as it is (placeholders, returns, batching);
elsewhere a thin adapter calls the bloc and returns what the reference expects.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import gymnasium as gym
import numpy as np

from blocs import collector as _collector
from blocs.batch import PaddedBatch, pad_trajectories
from blocs.loss import pseudo_loss
from blocs.optimizer import adam_train_op
from blocs.placeholders import make_inputs
from blocs.policy import categorical_policy, sample_action
from blocs.returns import reward_to_go
from blocs.tf1 import tf, tf1

ACTIVATION = "tanh"
"""The reference's policy is a tanh MLP; the project's is built with the same activation."""


class Policy(NamedTuple):
    logp: tf.Tensor
    action: tf.Tensor
    variables: list
    logits: tf.Tensor


def sampling_seed() -> tf.Tensor:
    """[2] int64 seed of the stateless sampler: the graph seed and a counter bumped at every sampling call.

    The agent feeds the counter from Python; here a non-trainable variable plays that role, so the policy
    needs no extra feed.
    """
    with tf1.variable_scope("sample_counter"):
        counter = tf1.get_variable("calls", [], tf.int64, initializer=tf1.zeros_initializer(), trainable=False)
    graph_seed = tf1.get_default_graph().seed or 0
    return tf.stack([tf.constant(graph_seed, tf.int64), tf1.assign_add(counter, 1)], name="sample_seed")


def policy(obs: tf.Tensor, act: tf.Tensor, num_actions: int, hidden_sizes: Sequence[int]) -> Policy:
    """``blocs.policy.categorical_policy`` and ``blocs.policy.sample_action``."""
    pi = categorical_policy(obs, act, num_actions, hidden_sizes, ACTIVATION)
    action = sample_action(pi.logits, sampling_seed())
    return Policy(logp=pi.logp, action=action, variables=pi.variables, logits=pi.logits)


def make_loss(check_numerics: bool = True):
    """``blocs.loss.pseudo_loss`` (its entropy term is only reported, so it gets zeros here)."""

    def loss(logp: tf.Tensor, q_values: tf.Tensor, mask: tf.Tensor) -> tf.Tensor:
        return pseudo_loss(logp, q_values, mask, tf.zeros_like(logp), check_numerics=check_numerics).total

    return loss


def optimizer(loss_value: tf.Tensor, variables: list, lr: float) -> tf.Operation:
    """``blocs.optimizer.adam_train_op``."""
    return adam_train_op(loss_value, variables, lr).train_op


def unpad(batch: PaddedBatch) -> list[tuple]:
    """The trajectories of a PaddedBatch, each ``(obs[L], act[L], rew[L], terminated, truncated)``."""
    return [(batch.obs[i, :length], batch.act[i, :length], batch.rew[i, :length], bool(batch.terminated[i]),
             bool(batch.truncated[i])) for i, length in enumerate(batch.lengths)]


class Collector:
    """``blocs.collector.Collector``; its PaddedBatch is handed on as the list of trajectories it holds,
    so that batching stays a part of its own."""

    collector_class = _collector.Collector

    def __init__(self, env: gym.vector.VectorEnv, seed: int | None = None):
        self.collector = self.collector_class(env, seed=seed)

    def collect(self, act, batch_size: int) -> list[tuple]:
        return unpad(self.collector.collect(act, batch_size))


def returns(rew: np.ndarray, mask: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """``blocs.returns.reward_to_go``."""
    return reward_to_go(rew, mask, gamma)


def batching(trajectories, obs_dim: int) -> PaddedBatch:
    """``blocs.batch.pad_trajectories``."""
    return pad_trajectories(trajectories, obs_dim)


def parts(check_numerics: bool = True) -> dict:
    """Part name -> the project's implementation."""
    return {"placeholders": make_inputs, "policy": policy, "loss": make_loss(check_numerics),
            "optimizer": optimizer, "collector": Collector, "returns": returns, "batching": batching}
