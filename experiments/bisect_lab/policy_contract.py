"""The policy's contract: its signature on graph objects, checked where it ran, then what its log-probabilities
and its sampled actions must be, judged in the command's process: log pi <= 0, pi(.|s) summing to 1 over the
actions, and actions drawn from pi(.|s)."""
from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np

from agents.reference import parts as reference
from blocs.tf1 import tf, tf1
from experiments.bisect_lab.contract_base import (ContractFailure, Probe, Report, Seen, call_part, expect, fmt,
                                                 from_part_error, pair)

NUM_ACTIONS, DRAWS = 3, 6000


def _policy_obs() -> np.ndarray:
    """The observations the policy's log-probabilities are read on; the probe and the judge each make them."""
    return np.random.default_rng(0).uniform(-1, 1, (2, 3, 4)).astype(np.float32)


def probe_policy(fn: Callable, probe: Probe) -> None:
    graph = tf.Graph()
    with graph.as_default():
        tf1.set_random_seed(0)
        ph = reference.placeholders(gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32),
                                    gym.spaces.Discrete(NUM_ACTIONS))
        pi = call_part("policy(obs, act, num_actions=3, hidden_sizes=(8,))", fn, ph.obs, ph.act, NUM_ACTIONS, (8,))
        try:
            reference.check_policy(pi)
        except reference.PartError as exc:
            raise from_part_error(exc, "part 'policy': ", "") from None
        probe.passed("logp [N, T] float32, action [N, T] int32 and a list of variables")
        grads = tf.gradients(pi.logp, list(pi.variables))
        missing = [v.name for v, g in zip(pi.variables, grads) if g is None]
        expect(not missing, f"policy: logp must depend on every variable in policy.variables: expected a "
                             f"gradient for every one, got none for {missing}", "a gradient for every one",
                f"none for {missing}")
        probe.passed("every variable gets a gradient from logp")
        init = tf1.global_variables_initializer()
        with tf1.Session(graph=graph) as session:
            session.run(init)
            obs = _policy_obs()
            logps = np.stack([session.run(pi.logp, {ph.obs: obs, ph.act: np.full((2, 3), a, np.int32)})
                              for a in range(NUM_ACTIONS)])
            state = np.repeat(obs[:1, :1], DRAWS, axis=1)  # one state, drawn from `DRAWS` times
            sampled = session.run(pi.action, {ph.obs: state, ph.act: np.zeros((1, DRAWS), np.int32)})
    probe.value((logps, sampled))


def judge_policy(seen: Seen, report: Report) -> None:
    logps, sampled = (np.asarray(v) for v in seen.next())
    obs, num_actions = _policy_obs(), NUM_ACTIONS
    largest = fmt(logps.max(), 3)
    expect(np.all(logps <= 1e-6), f"policy: logp is log pi(a|s), a log-probability, so it must be <= 0; got "
                                   f"{largest}", "<= 0", largest)
    total = np.exp(logps).sum(axis=0)
    if not np.allclose(total, 1.0, atol=1e-4):
        n, t = np.argwhere(~np.isclose(total, 1.0, atol=1e-4))[0]
        expected, came = pair(1.0, total[n, t])
        raise ContractFailure(f"policy: pi(a|s) summed over the {num_actions} actions must be 1 in every state: "
                              f"in state obs[{n}, {t}] = {fmt(obs[n, t], 3)} expected {expected}, got {came} "
                              f"(log_softmax of the logits, not the logits)", expected, came)
    report.passed.append("pi(.|s) sums to 1 over the actions")
    check_sampling(report, obs[0, 0], np.exp(logps[:, 0, 0]), sampled, num_actions)


def check_sampling(report: Report, state: np.ndarray, state_probs: np.ndarray, sampled: np.ndarray,
                   num_actions: int) -> None:
    """The policy's actions drawn from one ``state`` lie in the action range and follow pi(.|s)."""
    draws = sampled.size
    got_range = f"{sampled.min()}..{sampled.max()}"
    expect(sampled.min() >= 0 and sampled.max() < num_actions,
            f"policy: sampled actions must lie in 0..{num_actions - 1}, got {got_range}", f"0..{num_actions - 1}",
            got_range)
    freq = np.bincount(sampled.ravel(), minlength=num_actions) / draws
    tolerance = 5 * np.sqrt(state_probs * (1 - state_probs) / draws) + 1e-3
    expected, came = pair(state_probs, freq)
    expect(np.all(np.abs(freq - state_probs) <= tolerance),
            f"policy: the sampled actions must follow pi(.|s): in state obs[0, 0] = {fmt(state, 3)} pi gives "
            f"{expected}, {draws} draws gave frequencies {came}", expected, came)
    report.passed.append("actions are sampled from pi(.|s)")
