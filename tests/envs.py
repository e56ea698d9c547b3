"""Purpose-built environments for the collector tests, registered on import.

``Counter-v0``: the observation is ``[t, L]`` where t is the step counter of the episode and L its length
(drawn at reset from the env's RNG). The reward after action a in state t is ``100 * t + a + 1``, never 0,
so an autoreset transition (reward 0) or a shifted observation is caught at once. The episode terminates
after L steps. ``CounterTruncated-v0`` is the same with a 4-step time limit, which truncates.

``BoxEcho-v0``: a 2-D Box action with bounds [-1, 1] x [0, 2]; the env keeps every action it receives in
``received`` and pays the first component, so a test can see what reached it. Episodes last 5 steps.
``MultiDiscrete-v0``: a MultiDiscrete action space, which the agent does not handle.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

MAX_LENGTH = 12


class CounterEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, max_length: int = MAX_LENGTH, num_actions: int = 2):
        self.max_length = max_length
        self.observation_space = gym.spaces.Box(0.0, float(max_length), shape=(2,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(num_actions)
        self.t = 0
        self.length = 1
        self.resets = 0

    def _obs(self) -> np.ndarray:
        return np.array([self.t, self.length], np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.resets += 1
        self.t = 0
        self.length = int(self.np_random.integers(1, self.max_length + 1))
        return self._obs(), {}

    def step(self, action):
        reward = 100.0 * self.t + int(action) + 1.0
        self.t += 1
        return self._obs(), reward, self.t >= self.length, False, {}


def reward_of(obs: np.ndarray, act: np.ndarray) -> np.ndarray:
    """The reward Counter-v0 gives after ``act`` in ``obs`` (vectorised)."""
    return 100.0 * obs[..., 0] + act + 1.0


class BoxEchoEnv(gym.Env):
    metadata = {"render_modes": []}
    LENGTH = 5

    def __init__(self):
        self.observation_space = gym.spaces.Box(0.0, float(self.LENGTH), shape=(1,), dtype=np.float32)
        self.action_space = gym.spaces.Box(np.array([-1.0, 0.0], np.float32), np.array([1.0, 2.0], np.float32))
        self.received = []
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([self.t], np.float32), {}

    def step(self, action):
        self.received.append(np.array(action, copy=True))
        self.t += 1
        return np.array([self.t], np.float32), float(action[0]), self.t >= self.LENGTH, False, {}


class MultiDiscreteEnv(CounterEnv):
    def __init__(self):
        super().__init__()
        self.action_space = gym.spaces.MultiDiscrete([2, 3])


if "Counter-v0" not in gym.registry:
    gym.register("Counter-v0", entry_point=CounterEnv)
    gym.register("CounterTruncated-v0", entry_point=CounterEnv, max_episode_steps=4)
    gym.register("BoxEcho-v0", entry_point=BoxEchoEnv)
    gym.register("MultiDiscrete-v0", entry_point=MultiDiscreteEnv)


class ConstantChainEnv(gym.Env):
    """``ConstantChain-v0``: the observation is always ``[1]``, every episode lasts ``length`` steps, and
    action a pays ``offset + a``. A policy of this env is one distribution pi over the actions, so
    J = length * sum_a pi(a) (offset + a) and its gradient are known in closed form (see
    :func:`chain_logit_gradient`); the offset makes baselines matter.
    """

    metadata = {"render_modes": []}

    def __init__(self, length: int = 3, offset: float = 2.0, num_actions: int = 2):
        self.length, self.offset = length, offset
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(num_actions)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.ones(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.ones(1, np.float32), self.offset + float(action), self.t >= self.length, False, {}


def chain_logit_gradient(probs: np.ndarray, length: int = 3, offset: float = 2.0) -> np.ndarray:
    """dJ/dz for the logits z of the policy on ConstantChain: length * sum_a r_a pi_a (e_a - pi)."""
    rewards = offset + np.arange(len(probs))
    return length * (probs * rewards - probs * (probs @ rewards))


if "ConstantChain-v0" not in gym.registry:
    gym.register("ConstantChain-v0", entry_point=ConstantChainEnv)


class NanRewardEnv(CounterEnv):
    """Counter-v0 whose rewards turn NaN once the env has taken ``nan_after`` steps (over all its episodes)."""

    def __init__(self, nan_after: int = 40):
        super().__init__()
        self.nan_after = nan_after
        self.steps_taken = 0

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        self.steps_taken += 1
        return obs, float("nan") if self.steps_taken > self.nan_after else reward, terminated, truncated, info


class NanObservationEnv(CounterEnv):
    """Counter-v0 whose observations turn NaN once the env has taken ``nan_after`` steps (over all its
    episodes); with ``nan_after`` None the observation of its first reset is NaN."""

    def __init__(self, nan_after: int | None = 40):
        super().__init__()
        self.nan_after = nan_after
        self.steps_taken = 0

    def _obs(self) -> np.ndarray:
        broken = self.nan_after is None or self.steps_taken > self.nan_after
        return np.full(2, np.nan, np.float32) if broken else super()._obs()

    def step(self, action):
        self.steps_taken += 1
        return super().step(action)


class HugeRewardEnv(CounterEnv):
    """Counter-v0 paying ``reward`` a step once it has taken ``after`` steps, finite (float64) but too large for
    the float32 the graph computes in: a NaN/Inf of the numbers, not of the env. At 1e39 (``HugeReward-v0``,
    from the first step; ``HugeRewardLater-v0`` after 40) the weights overflow; at 1e20 (``LargeReward-v0``)
    they do not, nor does any gradient, but their norm does."""

    def __init__(self, reward: float = 1e39, after: int = 0):
        super().__init__()
        self.reward, self.after, self.steps_taken = reward, after, 0

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        self.steps_taken += 1
        return obs, self.reward if self.steps_taken > self.after else reward, terminated, truncated, info


if "NanReward-v0" not in gym.registry:
    gym.register("NanReward-v0", entry_point=NanRewardEnv)
    gym.register("NanObservation-v0", entry_point=NanObservationEnv)
    gym.register("NanResetObservation-v0", entry_point=NanObservationEnv, kwargs={"nan_after": None})
    gym.register("HugeReward-v0", entry_point=HugeRewardEnv)
    gym.register("HugeRewardLater-v0", entry_point=HugeRewardEnv, kwargs={"after": 40})
    gym.register("LargeReward-v0", entry_point=HugeRewardEnv, kwargs={"reward": 1e20})


class KillsItsProcessEnv(CounterEnv):
    """Counter-v0 whose first step kills the process it runs in (SIGKILL), as a crash in native code would."""

    def step(self, action):
        import os
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


if "KillsItsProcess-v0" not in gym.registry:
    gym.register("KillsItsProcess-v0", entry_point=KillsItsProcessEnv)


class TensorFlowProbeEnv(gym.Env):
    """``TensorFlowProbe-v0``: tells whether TensorFlow is loaded in the process the env runs in. Each step
    pays -1 if it is and +1 if not, so a played episode's return shows where the env lived; episodes last
    ``LENGTH`` steps, and ``rgb_array`` frames are a small gray square whose shade is the step counter.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    LENGTH = 3

    def __init__(self, render_mode=None):
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(0.0, float(self.LENGTH), shape=(1,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([self.t], np.float32), {}

    def step(self, action):
        import sys

        self.t += 1
        reward = -1.0 if "tensorflow" in sys.modules else 1.0
        return np.array([self.t], np.float32), reward, self.t >= self.LENGTH, False, {}

    def render(self):
        return np.full((16, 16, 3), 40 * self.t, np.uint8)


class KilledOnRenderEnv(TensorFlowProbeEnv):
    """``KilledOnRender-v0``: its renderer kills the process it runs in (SIGKILL), as a crashing renderer
    would. Only ever render it in a child process."""

    def render(self):
        import os
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


if "TensorFlowProbe-v0" not in gym.registry:
    gym.register("TensorFlowProbe-v0", entry_point=TensorFlowProbeEnv)
    gym.register("KilledOnRender-v0", entry_point=KilledOnRenderEnv)


class SignalSwallowingEnv(CounterEnv):
    """Counter-v0 that, at its ``at``-th step, sends ``signum`` to its own process and swallows the exception
    the signal raises there, as library code with a broad ``except`` does: a command that lets signals raise
    inside library calls loses that stop; one that records them in its own handler does not."""

    def __init__(self, at: int = 150, signum: int = 2):
        super().__init__()
        self.at, self.signum, self.steps_taken = at, signum, 0

    def step(self, action):
        import os
        import time

        self.steps_taken += 1
        if self.steps_taken == self.at:
            try:
                os.kill(os.getpid(), self.signum)
                time.sleep(0.05)
            except BaseException:  # noqa: B902 - the library's broad except this env stands for
                pass
        return super().step(action)


if "SwallowsSigint-v0" not in gym.registry:
    gym.register("SwallowsSigint-v0", entry_point=SignalSwallowingEnv, kwargs={"signum": 2})
    gym.register("SwallowsSigterm-v0", entry_point=SignalSwallowingEnv, kwargs={"signum": 15})


class BrokenEnv(CounterEnv):
    """Counter-v0 with one promise broken: ``fail`` is where (``init``, ``reset``, ``step``, ``no-action-space``,
    ``obs-shape``, or ``asked``: reset raises while the environment variable ``RESET_FAILS`` is 1), after
    ``after`` steps for ``step`` and ``after`` resets for ``reset``; ``error`` is what it raises there
    (KeyboardInterrupt for the ``Interrupting...`` ids: the env's own raise, no Ctrl-C)."""

    def __init__(self, fail: str, after: int = 0, error: type = RuntimeError):
        self.error = error
        if fail == "init":
            raise error("no such device")
        super().__init__()
        if fail == "no-action-space":
            del self.action_space
        self.fail, self.after, self.steps_taken = fail, after, 0

    def reset(self, *, seed=None, options=None):
        import os

        if self.fail == "reset" and self.resets >= self.after or self.fail == "asked" and os.environ.get(
                "RESET_FAILS") == "1":
            raise self.error("reset failed")
        obs, info = super().reset(seed=seed)
        return (np.zeros(3, np.float32) if self.fail == "obs-shape" else obs), info

    def step(self, action):
        self.steps_taken += 1
        if self.fail == "step" and self.steps_taken > self.after:
            raise self.error("the simulator crashed")
        return super().step(action)


if "BrokenInit-v0" not in gym.registry:
    for _fail in ("init", "reset", "step", "no-action-space", "obs-shape"):
        gym.register(f"Broken{_fail.title().replace('-', '')}-v0", entry_point=BrokenEnv, kwargs={"fail": _fail})
    gym.register("BrokenStepLater-v0", entry_point=BrokenEnv, kwargs={"fail": "step", "after": 600})
    gym.register("BrokenResetLater-v0", entry_point=BrokenEnv, kwargs={"fail": "reset", "after": 1})
    gym.register("BrokenResetWhenAsked-v0", entry_point=BrokenEnv, kwargs={"fail": "asked"})
    for _fail in ("init", "reset", "step"):
        gym.register(f"Interrupting{_fail.title()}-v0", entry_point=BrokenEnv,
                     kwargs={"fail": _fail, "error": KeyboardInterrupt})
    gym.register("InterruptingResetLater-v0", entry_point=BrokenEnv,
                 kwargs={"fail": "reset", "after": 1, "error": KeyboardInterrupt})
    gym.register("InterruptingStepLater-v0", entry_point=BrokenEnv,
                 kwargs={"fail": "step", "after": 600, "error": KeyboardInterrupt})


class NeverEndingEnv(CounterEnv):
    """Counter-v0 whose episodes never end: no termination, and registered without a time limit; with
    ``when_asked``, only while the environment variable ``NEVER_ENDS`` is 1 (so a run can be trained on it)."""

    def __init__(self, when_asked: bool = False):
        super().__init__()
        self.when_asked = when_asked

    def step(self, action):
        import os

        obs, reward, terminated, truncated, info = super().step(action)
        if not self.when_asked or os.environ.get("NEVER_ENDS") == "1":
            terminated = truncated = False
        return obs, reward, terminated, truncated, info


if "NeverEnding-v0" not in gym.registry:
    gym.register("NeverEnding-v0", entry_point=NeverEndingEnv)
    gym.register("NeverEndingWhenAsked-v0", entry_point=NeverEndingEnv, kwargs={"when_asked": True})
    gym.register("NeverEndingWithLimit-v0", entry_point=NeverEndingEnv, max_episode_steps=20_000)


class HangingEnv(CounterEnv):
    """Counter-v0 whose ``after``-th step never returns (a simulator waiting for what never comes)."""

    def __init__(self, after: int = 20):
        super().__init__()
        self.after, self.steps_taken = after, 0

    def step(self, action):
        import time

        self.steps_taken += 1
        while self.steps_taken >= self.after:
            time.sleep(1)
        return super().step(action)


if "HangingStep-v0" not in gym.registry:
    gym.register("HangingStep-v0", entry_point=HangingEnv)


class ArrayRewardEnv(CounterEnv):
    """Counter-v0 whose ``step()`` returns its reward as an array of ``size`` (default two): its vector env cannot
    store it."""

    def __init__(self, size=2):
        super().__init__()
        self.size = size

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, np.full(self.size, reward), terminated, truncated, info


if "ArrayReward-v0" not in gym.registry:
    gym.register("ArrayReward-v0", entry_point=ArrayRewardEnv)
    gym.register("ArrayRewardOfOne-v0", entry_point=ArrayRewardEnv, kwargs={"size": 1})
