"""The seven parts of the reference, each the plainest version of its signature, and the checks of what a part
returns (:func:`check_placeholders`, :func:`check_policy`, :func:`check_batch`), which the harness runs on
every part it is given and the exercises run on a learner's.

The seven signatures (N trajectories, T the longest, D the observation size, A the number of actions):

==============  ===================================================================================
placeholders    ``(observation_space, action_space) -> obj`` with tensors ``obs`` [N, T, D] float32,
                ``act`` [N, T] int32, ``q_values`` [N, T] float32, ``mask`` [N, T] float32
policy          ``(obs, act, num_actions, hidden_sizes) -> obj`` with ``logp`` [N, T] float32
                (log pi(act|obs)), ``action`` [N, T] int32 (a_t ~ pi(.|obs), sampled in the graph) and
                ``variables`` (the list of trainable variables)
loss            ``(logp, q_values, mask) -> scalar float32 tensor`` (the pseudo-loss to minimise)
optimizer       ``(loss, variables, lr) -> op`` that takes one gradient step when run
collector       ``(env, seed) -> obj`` with ``collect(act, batch_size) -> list of trajectories``, each a
                tuple ``(obs [L, D], act [L], rew [L], terminated, truncated)``; ``act(obs [n, D]) -> [n]``
returns         ``(rew [N, T], mask [N, T], gamma) -> weights [N, T]`` float (the reward-to-go)
batching        ``(trajectories, obs_dim) -> obj`` with numpy ``obs`` [N, T, D] float32, ``act`` [N, T]
                int, ``rew`` [N, T] float and ``mask`` [N, T] float32 (1 on real steps, 0 on padding)
==============  ===================================================================================

The names of the parts, in the bisect's default order, are :data:`agents.reference.names.PART_NAMES`.
"""
from __future__ import annotations

import contextlib
from typing import Callable, Iterable, NamedTuple, Sequence

import gymnasium as gym
import numpy as np

from blocs import checks
from blocs.tf1 import tf, tf1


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


# --- placeholders -----------------------------------------------------------------------------------------

class Placeholders(NamedTuple):
    obs: tf.Tensor
    act: tf.Tensor
    q_values: tf.Tensor
    mask: tf.Tensor


def placeholders(observation_space: gym.spaces.Box, action_space: gym.spaces.Discrete) -> Placeholders:
    """The graph's inputs: a padded batch of N trajectories of T steps, and the weight of each step."""
    obs_dim = int(np.prod(observation_space.shape))
    with tf1.name_scope("inputs"):
        return Placeholders(
            obs=tf1.placeholder(tf.float32, [None, None, obs_dim], name="obs"),
            act=tf1.placeholder(tf.int32, [None, None], name="act"),
            q_values=tf1.placeholder(tf.float32, [None, None], name="q_values"),
            mask=tf1.placeholder(tf.float32, [None, None], name="mask"))


# --- policy -----------------------------------------------------------------------------------------------

class Policy(NamedTuple):
    logp: tf.Tensor
    action: tf.Tensor
    variables: list


def policy(obs: tf.Tensor, act: tf.Tensor, num_actions: int, hidden_sizes: Sequence[int]) -> Policy:
    """pi_theta(a|s): a tanh MLP giving logits; log pi of the fed actions, and actions sampled from pi."""
    with tf1.variable_scope("policy") as scope:
        obs_dim = int(obs.shape[-1])
        x = tf.reshape(obs, [-1, obs_dim])  # [N*T, D]: every step of every trajectory
        sizes = [obs_dim] + list(hidden_sizes)
        for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
            w = tf1.get_variable(f"w{i}", [n_in, n_out], initializer=tf1.glorot_uniform_initializer())
            b = tf1.get_variable(f"b{i}", [n_out], initializer=tf1.zeros_initializer())
            x = tf.tanh(tf.matmul(x, w) + b)
        w = tf1.get_variable("w_out", [sizes[-1], num_actions], initializer=tf1.glorot_uniform_initializer())
        b = tf1.get_variable("b_out", [num_actions], initializer=tf1.zeros_initializer())
        flat_logits = tf.matmul(x, w) + b  # [N*T, A]
        leading = tf.shape(obs)[:2]
        log_probs = tf.reshape(tf.nn.log_softmax(flat_logits), tf.concat([leading, [num_actions]], 0))
        logp = tf.reduce_sum(tf.one_hot(act, num_actions) * log_probs, axis=-1, name="logp")
        sampled = tf.random.categorical(flat_logits, 1, dtype=tf.int32)  # [N*T, 1]
        action = tf.reshape(sampled, leading, name="action")
        variables = tf1.trainable_variables(scope.name + "/")
    return Policy(logp=logp, action=action, variables=variables)


# --- loss -------------------------------------------------------------------------------------------------

def loss(logp: tf.Tensor, q_values: tf.Tensor, mask: tf.Tensor) -> tf.Tensor:
    """The pseudo-loss whose gradient is minus the policy-gradient estimate (padding masked out)."""
    with tf1.name_scope("loss"):
        return -tf.reduce_sum(mask * logp * tf.stop_gradient(q_values)) / tf.reduce_sum(mask)


# --- optimizer --------------------------------------------------------------------------------------------

def optimizer(loss_value: tf.Tensor, variables: list, lr: float) -> tf.Operation:
    """theta <- theta + alpha * grad J, with Adam."""
    with tf1.variable_scope("optimizer"):
        return tf1.train.AdamOptimizer(learning_rate=lr).minimize(loss_value, var_list=variables)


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


def check_placeholders(ph, obs_dim: int) -> None:
    """The placeholders part's output: ``obs`` [N, T, obs_dim] float32, ``act`` [N, T] int32, ``q_values`` and
    ``mask`` [N, T] float32; PartError otherwise."""
    with blame("placeholders"):
        checks.attributes("placeholders", ph, ("obs", "act", "q_values", "mask"))
        for name, shape, dtype in (("obs", (None, None, obs_dim), tf.float32), ("act", (None, None), tf.int32),
                                   ("q_values", (None, None), tf.float32), ("mask", (None, None), tf.float32)):
            checks.tensor(f"placeholders.{name}", getattr(ph, name), shape=shape, dtype=dtype)


def check_policy(pi) -> None:
    """The policy part's output: ``logp`` [N, T] float32, ``action`` [N, T] int32 and a non-empty list of
    ``variables``; PartError otherwise."""
    with blame("policy"):
        checks.attributes("policy", pi, ("logp", "action", "variables"))
        checks.tensor("policy.logp", pi.logp, shape=(None, None), dtype=tf.float32)
        checks.tensor("policy.action", pi.action, shape=(None, None), dtype=tf.int32)
    if not list(pi.variables) or not all(isinstance(v, tf.Variable) for v in pi.variables):
        got = str([type(v).__name__ for v in pi.variables])
        raise PartError("policy", f"policy.variables: expected a non-empty list of tf.Variable, got {got}",
                        "a non-empty list of tf.Variable", got)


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
