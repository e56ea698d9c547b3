"""The collector's contract: a purpose-built env whose observation is its own step counter (and episode
length) and whose reward names the step and the action, so that every trajectory the learner's collector
returns can be checked step by step: s_t with a_t, the reward that followed, whole episodes from a reset, no
autoreset step, the env's own terminated and truncated. Like the other numpy parts' contracts
(:mod:`experiments.bisect_lab.numpy_contracts`), it imports no TensorFlow."""
from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np

from agents.reference import numpy_parts as reference
from blocs import checks
from experiments.bisect_lab.contract_base import (ContractFailure, Probe, Report, Seen, call_part, close, expect,
                                                 fmt, pair)


class CounterEnv(gym.Env):
    """A sub-env whose observation is (step in the episode, episode length) and whose reward names the step
    and the action: 100 t + a + 1. Episodes last 1 to 7 steps (drawn from its generator); those of 7 steps
    end truncated, the others terminated."""

    metadata = {"render_modes": []}
    observation_space = gym.spaces.Box(0.0, 10.0, shape=(2,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.length = 0, int(self.np_random.integers(1, 8))
        return np.array([self.t, self.length], np.float32), {}

    def step(self, action):
        reward = 100.0 * self.t + int(action) + 1.0
        self.t += 1
        end = self.t >= self.length
        return (np.array([self.t, self.length], np.float32), reward, end and self.length != 7,
                end and self.length == 7, {})


def probe_collector(fn: Callable, probe: Probe) -> None:
    env = gym.vector.SyncVectorEnv([CounterEnv for _ in range(3)])

    def act(obs):
        obs = np.asarray(obs)
        expect(obs.shape == (3, 2), f"collector: act() takes the observations of all sub-envs, [3, 2] here, got "
                                     f"shape {list(obs.shape)}", "[3, 2]", str(list(obs.shape)))
        return (obs[:, 0].astype(np.int32) + 1) % 2  # a_t is a function of s_t, so the batch can be checked

    try:
        collector = call_part("the collector's constructor (env, seed=0)", fn, env, 0)
        expect(callable(getattr(collector, "collect", None)), f"collector: expected an object with a method "
                                                                f"collect(act, batch_size), got a "
                                                                f"{type(collector).__name__} without one",
                "an object with a method collect", f"a {type(collector).__name__} without one")
        for call in (1, 2):
            items = call_part(f"collect(act, batch_size=40), call {call}",  # a generator runs in it too
                              lambda: reference.as_trajectories(collector.collect(act, 40)))
            _trajectories(items, call)
            probe.value(items)
    finally:
        env.close()


def _trajectories(items, call: int) -> None:
    """The trajectories' signature: checked on the part's own objects where it ran, and again on the plain
    arrays it sent."""
    try:
        checks.trajectories(items, 2, where=f"collect() call {call}")
    except checks.CheckError as exc:
        raise ContractFailure(f"collector: {exc}", exc.expected, exc.got) from None


def judge_collector(seen: Seen, report: Report) -> None:
    for call in (1, 2):
        items = reference.as_trajectories(seen.next())
        _trajectories(items, call)
        if call == 1:
            report.passed.append("a list of (obs [L, 2], act [L], rew [L], terminated, truncated)")
        steps = sum(len(tr.act) for tr in items)
        expect(steps >= 40, f"collector: call {call}: expected at least batch_size = 40 steps, got {steps}",
                "at least batch_size = 40 steps", str(steps))
        for i, tr in enumerate(items):
            check_episode(tr, f"collector: call {call}, trajectory {i}")
    report.passed.append("complete trajectories from a reset, s_t with a_t and the reward that followed")
    report.passed.append("no autoreset step recorded, no episode carried over between calls")


def check_episode(tr, where: str) -> None:
    """One trajectory of a CounterEnv: a whole episode from its reset, s_t with a_t, the reward that followed
    and the env's flags. The env's observation is (step in the episode, episode length)."""
    obs = np.asarray(tr.obs)
    steps = obs[:, 0].astype(int)
    seen = f"observations of steps {fmt(steps)} of an episode of {int(obs[0, 1])}"
    if np.array_equal(steps, np.arange(1, len(obs) + 1)):
        raise ContractFailure(f"{where}: obs[t] must be s_t, the observation a_t was chosen from: expected "
                              f"{fmt(np.arange(len(obs)))}, got {fmt(steps)}, s_(t+1), the one that came after "
                              f"it", fmt(np.arange(len(obs))), fmt(steps))
    expect(steps[0] == 0, f"{where} starts at step {steps[0]} of an episode ({seen}): every trajectory must start "
                           f"at a reset observation, step 0 (no episode carried over or cut)", "step 0",
            f"step {steps[0]}")
    expect(np.array_equal(steps, np.arange(len(obs))),
            f"{where}: expected the steps {fmt(np.arange(len(obs)))} of one episode in order, got {seen}",
            fmt(np.arange(len(obs))), fmt(steps))
    length = int(obs[0, 1])
    expect(len(obs) == length, f"{where}: expected {length} steps, the whole episode, got {len(obs)} steps "
                                f"({seen}): record every step from the reset to the end, and only those",
            f"{length} steps", f"{len(obs)} steps")
    want_act = (steps + 1) % 2
    expected, came = pair(want_act, np.asarray(tr.act))
    expect(np.array_equal(np.asarray(tr.act), want_act),
            f"{where}: act[t] must be the action act() returned for obs[t]: for {seen} expected act {expected}, "
            f"got {came}", expected, came)
    want_rew = 100.0 * steps + want_act + 1.0
    expected, came = pair(want_rew, np.asarray(tr.rew, dtype=np.float64))
    expect(close(tr.rew, want_rew),
            f"{where}: rew[t] must be the reward of the step that took act[t] from obs[t]: for {seen} and act "
            f"{fmt(want_act)} expected rew {expected}, got {came}", expected, came)
    want_flags = f"terminated={length != 7}, truncated={length == 7}"
    got_flags = f"terminated={bool(tr.terminated)}, truncated={bool(tr.truncated)}"
    expect(want_flags == got_flags, f"{where}: terminated and truncated must be the env's flags at the episode's "
                                     f"last step (an episode of {length} steps): expected {want_flags}, got "
                                     f"{got_flags}", want_flags, got_flags)


PROBES = {"collector": probe_collector}
"""Part -> its probe, run where the part is imported."""
JUDGES = {"collector": judge_collector}
"""Part -> its judge, run in the command's process."""
