"""Known-broken versions of the project's parts: silent bugs for ``experiments.bisect --inject BUG``.

Each one keeps its part's signature and passes every check of :mod:`blocs.checks` (shapes, dtypes, mask,
finiteness): nothing crashes, nothing warns, the agent just does not learn. Only the integration test finds
them, which is the point the essay makes. Each bug is one change to the project's code, marked ``BUG``.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import numpy as np

from agents.reference import project_parts
from blocs.batch import PaddedBatch, pad_trajectories
from blocs.collector import Collector
from blocs.policy import categorical_policy, sample_action
from blocs.tf1 import tf, tf1


class Bug(NamedTuple):
    part: str
    """The part that holds the bug (one of agents.reference.PART_NAMES)."""
    summary: str
    """One line: what is wrong."""
    make: Callable[[bool], Callable]
    """check_numerics -> the broken implementation of the part."""


# --- collector: s_{t+1} recorded with a_t (the silent error the essay spells out) -------------------------

class NextObsCollector(Collector):
    """``blocs.collector.Collector`` with the observation stored after the step instead of before it."""

    def _after_step(self, v: int, next_obs: np.ndarray) -> None:
        self._obs[v] = next_obs  # BUG: s_{t+1}, the observation after a_t, stored with a_t


class NextObsProjectCollector(project_parts.Collector):
    collector_class = NextObsCollector


# --- batching: trajectories misaligned (the essay's uneven-trajectories trap) ------------------------------

def ragged_batching(trajectories, obs_dim: int) -> PaddedBatch:
    """``pad_trajectories``, then observations and actions moved to the end of their rows (padded at the
    front, as some sequence-padding helpers do by default) while rewards and mask stay at the start."""
    batch = pad_trajectories(trajectories, obs_dim)
    obs, act = np.zeros_like(batch.obs), np.zeros_like(batch.act)
    t_max = batch.mask.shape[1]
    for i, length in enumerate(batch.lengths):
        obs[i, t_max - length:] = batch.obs[i, :length]  # BUG: right-aligned; rew and mask are left-aligned
        act[i, t_max - length:] = batch.act[i, :length]
    return dataclasses.replace(batch, obs=obs, act=act)


# --- batching: padding counted as data ----------------------------------------------------------------------

def mask_ignored_batching(trajectories, obs_dim: int) -> PaddedBatch:
    """Padding filled with copies of each trajectory's last step, and the mask ignored: every step is real."""
    batch = pad_trajectories(trajectories, obs_dim)
    n, t_max = batch.mask.shape
    obs, act, rew = batch.obs.copy(), batch.act.copy(), batch.rew.copy()
    for i, length in enumerate(batch.lengths):
        obs[i, length:], act[i, length:], rew[i, length:] = obs[i, length - 1], act[i, length - 1], rew[i, length - 1]
    lengths = np.full(n, t_max, np.int64)
    mask = np.ones((n, t_max), np.float32)  # BUG: the padded steps count as real ones
    return dataclasses.replace(batch, obs=obs, act=act, rew=rew, mask=mask, lengths=lengths,
                               returns=rew.sum(axis=1))


# --- returns: an index off by one ------------------------------------------------------------------------

def rtg_off_by_one(rew: np.ndarray, mask: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """The recursion Q_t = r_t + gamma Q_{t+1} with Q_t read where Q_{t+1} is meant: the future never enters.

    Each step is weighted by its own reward only; on CartPole that is 1 everywhere, which says nothing about
    which actions were good. Two other off-by-ones do not stop learning there, measured with the reference
    on seeds 0-2: weighting a_t by Q_{t+1} (r_t left out) subtracts the constant 1 from every weight, a
    harmless baseline, and passes at epochs 28, 23, 24 (the reference: 30, 24, 27); weighting trajectory i
    by the reward-to-go of trajectory i-1 still passes on seeds 1 and 2, because the batch lists
    trajectories in the order they end, so neighbours have similar lengths.
    """
    rew = np.asarray(rew, np.float64) * mask
    out = np.zeros_like(rew)
    for t in range(rew.shape[1] - 1, -1, -1):
        out[:, t] = rew[:, t] + gamma * out[:, t]  # BUG: out[:, t] where out[:, t + 1] is meant
    return out * mask


# --- loss: the sign -----------------------------------------------------------------------------------------

def make_loss_sign(check_numerics: bool = True):
    """``blocs.loss.pseudo_loss`` without its leading minus: the update climbs the loss, so it descends J."""

    def loss(logp, q_values, mask):
        with tf1.name_scope("loss"):
            steps = tf.maximum(tf.reduce_sum(mask), 1.0, name="real_steps")
            value = tf.divide(tf.reduce_sum(mask * logp * tf.stop_gradient(q_values)), steps,  # BUG: no minus
                              name="pseudo_loss")
            if check_numerics:
                value = tf.debugging.check_numerics(value, "loss/pseudo_loss is NaN or Inf")
            return value

    return loss


# --- policy: sampling from parameters that are never updated ----------------------------------------------

def stale_policy(obs, act, num_actions: int, hidden_sizes) -> project_parts.Policy:
    """Actions sampled from a second copy of the network whose variables the optimizer never sees."""
    pi = categorical_policy(obs, act, num_actions, hidden_sizes, project_parts.ACTIVATION)
    with tf1.variable_scope("acting"):
        frozen = categorical_policy(obs, act, num_actions, hidden_sizes, project_parts.ACTIVATION)
    action = sample_action(frozen.logits, project_parts.sampling_seed())  # BUG: frozen.logits, not pi.logits
    return project_parts.Policy(logp=pi.logp, action=action, variables=pi.variables, logits=pi.logits)


BUGS: dict[str, Bug] = {
    "next-obs": Bug("collector", "stores s_{t+1}, the observation after a_t, with a_t (the essay's second error)",
                    lambda check: NextObsProjectCollector),
    "ragged-batch": Bug("batching", "observations and actions padded at the front, rewards and mask at the "
                        "back: steps misaligned (the essay's first error)", lambda check: ragged_batching),
    "rtg-off-by-one": Bug("returns", "the reward-to-go recursion reads Q_t for Q_{t+1}: each step weighted by "
                          "its own reward only", lambda check: rtg_off_by_one),
    "loss-sign": Bug("loss", "the pseudo-loss has the wrong sign: the update descends the return",
                     make_loss_sign),
    "mask-ignored": Bug("batching", "padding holds copies of the last step and the mask is all ones: "
                        "padding counted as data", lambda check: mask_ignored_batching),
    "stale-policy": Bug("policy", "actions sampled from a copy of the initial parameters that is never "
                        "updated", lambda check: stale_policy),
}
