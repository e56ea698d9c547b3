"""The reference's numpy parts (collector, returns, batching), the trajectory and the batch that flow between
parts, and the checks of a part's output that need no TensorFlow (:class:`PartError`, :func:`blame`,
:func:`check_batch`).

They are apart from the graph parts (:mod:`agents.reference.parts`, which imports them again) so that what uses
only them (an exercise's contract checks of a numpy part, the judge of any part) runs without importing
TensorFlow. Their signatures are in the table of :mod:`agents.reference.parts`.
"""
from __future__ import annotations

import contextlib
from typing import Callable, Iterable, NamedTuple, Sequence

import gymnasium as gym
import numpy as np

from blocs import checks


# --- the data that flows between parts --------------------------------------------------------------------

class Trajectory(NamedTuple):
    """One complete episode, from its reset observation to its end."""

    obs: np.ndarray
    """[L, D] float32: s_t, the observation a_t was chosen from."""
    act: np.ndarray
    """[L] int32: a_t."""
    rew: np.ndarray
    """[L] float64: r_{t+1}, the reward that followed a_t."""
    terminated: bool
    truncated: bool


# --- collector --------------------------------------------------------------------------------------------

class Collector:
    """Runs pi_theta on a vector env until ``batch_size`` steps are collected in complete trajectories.

    What a collector part is given and how it is called:

    - ``env`` is a gymnasium vector env (``gym.make_vec``, ``num_envs`` sub-envs stepped together) in
      gymnasium's default *next-step* autoreset mode: when a sub-env ends an episode (``terminated`` or
      ``truncated``), the following ``env.step`` only resets it, ignoring its action, paying 0 and returning
      the new episode's first observation. The harness wraps it to count every episode's return, which is
      what the pass criterion is judged on.
    - The factory is called once per seed as ``factory(env, seed)``; ``seed`` belongs in the first
      ``env.reset(seed=...)`` only, so that later batches continue the env's random stream.
    - ``collect(act, batch_size)`` is called once per epoch, with the current policy: ``act(obs)`` takes the
      observations of all sub-envs, ``[num_envs, D]``, and returns one sampled action per sub-env,
      ``[num_envs]`` int32 (one TensorFlow call; call it as often as needed).
    - It returns complete trajectories only, each from a reset observation to its end, all sampled by the
      policy of this call: a trajectory must not carry over into the next call (it would mix two policies).
      This one resets the env at every call, which drops the episodes in flight. Each trajectory is any
      sequence ``(obs [L, D], act [L], rew [L], terminated, truncated)``; the harness makes it a
      :class:`Trajectory`.

    The autoreset step is never recorded: its action was not taken and its reward is not earned.
    """

    def __init__(self, env: gym.vector.VectorEnv, seed: int | None = None):
        self.env = env
        self.seed = seed

    def collect(self, act: Callable[[np.ndarray], np.ndarray], batch_size: int) -> list[Trajectory]:
        n = self.env.num_envs
        obs, _ = self.env.reset(seed=self.seed)
        self.seed = None  # seeded once; later resets continue the env's random stream
        steps = [[] for _ in range(n)]      # (s_t, a_t, r_{t+1}) of the trajectory in progress, per sub-env
        recording = [True] * n              # sub-env i is in a trajectory that will be kept
        resetting = [False] * n             # sub-env i ended an episode; its next step is the reset
        trajectories, done_steps = [], 0
        while any(recording) or done_steps < batch_size:
            actions = act(obs)
            next_obs, rewards, terminated, truncated, _ = self.env.step(actions)
            in_progress = sum(len(s) for s, r in zip(steps, recording) if r)
            for i in range(n):
                if resetting[i]:  # this step only reset sub-env i: next_obs[i] is a new s_0
                    resetting[i] = False
                    recording[i] = done_steps + in_progress < batch_size
                    continue
                if recording[i]:
                    steps[i].append((obs[i], actions[i], rewards[i]))  # s_t with a_t, not s_{t+1}
                if terminated[i] or truncated[i]:
                    if recording[i]:
                        o, a, r = zip(*steps[i])
                        trajectories.append(Trajectory(np.array(o, np.float32), np.array(a, np.int32),
                                                       np.array(r, np.float64), bool(terminated[i]),
                                                       bool(truncated[i])))
                        done_steps += len(steps[i])
                    steps[i], recording[i], resetting[i] = [], False, True
            obs = next_obs
        return trajectories


# --- returns ----------------------------------------------------------------------------------------------

def returns(rew: np.ndarray, mask: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """The reward-to-go Q_t = sum_{t' >= t} gamma^(t'-t) r_t' of every step; 0 on padding."""
    q = np.zeros(rew.shape, np.float64)
    future = np.zeros(rew.shape[0], np.float64)
    for t in reversed(range(rew.shape[1])):
        future = rew[:, t] * mask[:, t] + gamma * future
        q[:, t] = future
    return q * mask


# --- batching ---------------------------------------------------------------------------------------------

class Batch(NamedTuple):
    obs: np.ndarray
    act: np.ndarray
    rew: np.ndarray
    mask: np.ndarray


def batching(trajectories: Sequence[Trajectory], obs_dim: int) -> Batch:
    """Trajectories of unequal lengths, zero-padded to the longest, with a mask of the real steps."""
    n, t_max = len(trajectories), max(len(tr[1]) for tr in trajectories)
    obs = np.zeros((n, t_max, obs_dim), np.float32)
    act = np.zeros((n, t_max), np.int32)
    rew = np.zeros((n, t_max), np.float64)
    mask = np.zeros((n, t_max), np.float32)
    for i, (o, a, r, _, _) in enumerate(trajectories):
        length = len(a)
        obs[i, :length], act[i, :length], rew[i, :length], mask[i, :length] = o, a, r, 1.0
    return Batch(obs, act, rew, mask)


# --- honouring the signatures -----------------------------------------------------------------------------

class PartError(Exception):
    """A part does not honour its signature; the message names the part and what was wrong, and ``expected``
    and ``got`` (when known) say what should have come and what did."""

    def __init__(self, part: str, message: str, expected: str | None = None, got: str | None = None):
        super().__init__(f"part {part!r}: {message}")
        self.part, self.expected, self.got = part, expected, got


@contextlib.contextmanager
def blame(part: str):
    """A CheckError raised on a part's output becomes a PartError naming the part."""
    try:
        yield
    except checks.CheckError as exc:
        raise PartError(part, str(exc), exc.expected, exc.got) from None


def as_trajectories(items) -> list:
    """A collector's output as a list; each 5-item sequence (tuple, list, ...) as a :class:`Trajectory`.
    Anything else is left for the checks to name (what is not iterable, None included, is returned as it is)."""
    if not isinstance(items, Iterable) or isinstance(items, (str, bytes)):
        return items
    out = []
    for item in items:
        if isinstance(item, (list, tuple)) and len(item) == 5:
            item = Trajectory(*item)
        out.append(item)
    return out


def check_batch(batch, num_trajectories: int, obs_dim: int) -> None:
    """The batching part's output for ``num_trajectories``: numpy ``obs`` [N, T, obs_dim] float32, ``act``
    [N, T] int, ``rew`` [N, T] float (0 on padding) and ``mask`` [N, T] float32; PartError otherwise."""
    with blame("batching"):
        checks.attributes("batch", batch, ("obs", "act", "rew", "mask"))
        checks.mask("batch.mask", batch.mask)
        n, t = batch.mask.shape
        if n != num_trajectories:
            raise checks.CheckError("batch", f"one row per trajectory ({num_trajectories})", f"{n} rows")
        checks.array("batch.mask", batch.mask, shape=(n, t), dtype=np.float32)
        checks.array("batch.obs", batch.obs, shape=(n, t, obs_dim), dtype=np.float32)
        checks.array("batch.act", batch.act, shape=(n, t), kind="i")
        checks.array("batch.rew", batch.rew, shape=(n, t), kind="f")
        checks.finite("batch.obs", batch.obs)
        checks.zero_on_padding("batch.rew", batch.rew, batch.mask)
