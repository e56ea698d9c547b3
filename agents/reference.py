"""A plain REINFORCE with reward-to-go, written to be read next to the essay's Algorithm 2.

It does not use the blocs it is compared with: every part is written here again, as plainly as possible.
The loop in :func:`train` is assembled from seven named parts (:data:`PART_NAMES`), each behind the
signature documented on its reference version below. ``experiments.bisect`` swaps parts for the project's
own (``agents.project_parts``), for a user's (``--part NAME=module:factory``) or for a known-broken one
(``agents.injected_bugs``), and re-runs the essay's integration test after each swap.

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

The pass criterion is the essay's integration test made robust (:class:`blocs.criterion.Criterion`): the
moving average of the batch mean return over a window of epochs (5 in the presets' targets) reaches the goal
(195 on CartPole-v0) within the epoch budget. The returns it is measured on
are counted by the harness on the environment itself (:class:`EpisodeReturns`), not by any part, so a broken
collector or batching cannot fool it. Training stops as soon as the criterion holds.
"""
from __future__ import annotations

import contextlib
import dataclasses
import importlib
import time
import warnings
from typing import Callable, NamedTuple, Sequence

import gymnasium as gym
import numpy as np

from blocs import checks
from blocs.config import Config
from blocs.criterion import Criterion
from blocs.tf1 import tf, tf1

PART_NAMES = ("placeholders", "policy", "loss", "optimizer", "collector", "returns", "batching")
"""The parts of the reference, in the order the essay's procedure inserts them by default."""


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


# --- assembling the parts ---------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Parts:
    """One implementation per part; the defaults are the reference's own."""

    placeholders: Callable = placeholders
    policy: Callable = policy
    loss: Callable = loss
    optimizer: Callable = optimizer
    collector: Callable = Collector
    returns: Callable = returns
    batching: Callable = batching


ALGORITHM = {"reward_to_go": True, "activation": "tanh", "normalize_obs": False, "baseline": "none",
             "normalize_advantages": False}
"""The Config values that are the reference's algorithm: it has no part for any other."""


@dataclasses.dataclass(frozen=True)
class Settings:
    """The integration test: what the reference takes from a :class:`blocs.config.Config`, and the pass
    criterion. ``experiments.bisect`` builds it from a preset and the preset's learning target."""

    env_id: str
    """gymnasium id, or ``package.module:EnvName-v0`` to import a module first."""
    epochs: int
    """Epoch budget of the criterion."""
    criterion: Criterion
    """The moving average of the batch mean return over ``criterion.window`` epochs must reach its goal."""
    batch_size: int
    """Minimum env steps per batch (complete trajectories)."""
    num_envs: int
    """Sub-environments of the vector env."""
    hidden_sizes: tuple
    """Hidden layers of the policy MLP."""
    lr: float
    """Adam learning rate."""
    gamma: float
    """Discount of the reward-to-go (1: undiscounted, as in the essay)."""
    checks: bool = True
    """Check every part's outputs each epoch (shapes, dtypes, mask, finiteness) with blocs.checks."""

    @classmethod
    def from_config(cls, config: Config, criterion: Criterion) -> "Settings":
        """The reference's settings from ``config`` (``check_numerics`` gives ``checks``)."""
        return cls(**{name: getattr(config, name) for name in config_fields()}, criterion=criterion,
                   checks=config.check_numerics)


def config_fields() -> tuple[str, ...]:
    """The Config fields the reference takes (the Settings fields that are Config fields)."""
    names = {f.name for f in dataclasses.fields(Config)}
    return tuple(f.name for f in dataclasses.fields(Settings) if f.name in names)


@dataclasses.dataclass
class Result:
    """What one seed of the integration test gave."""

    seed: int
    passed: bool
    epoch: int | None
    """The epoch at which the moving average first reached the goal (0-based), or None."""
    best_average: float
    """The best moving average seen (over the epochs run)."""
    returns: list
    """Batch mean return of each epoch run."""
    seconds: float


class PartError(Exception):
    """A part does not honour its signature; the message names the part and what was wrong."""

    def __init__(self, part: str, message: str):
        super().__init__(f"part {part!r}: {message}")
        self.part = part


class EpisodeReturns(gym.vector.VectorWrapper):
    """Counts the return of every episode that ends, on the env itself, for the pass criterion."""

    def __init__(self, env: gym.vector.VectorEnv):
        super().__init__(env)
        self.completed: list[float] = []
        self._running = np.zeros(env.num_envs)

    def reset(self, **kwargs):
        self._running[:] = 0.0
        return self.env.reset(**kwargs)

    def step(self, actions):
        obs, rew, terminated, truncated, info = self.env.step(actions)
        self._running += rew  # the autoreset step pays 0, so it changes nothing
        for i in np.nonzero(terminated | truncated)[0]:
            self.completed.append(float(self._running[i]))
            self._running[i] = 0.0
        return obs, rew, terminated, truncated, info

    def take(self) -> list[float]:
        out, self.completed = self.completed, []
        return out


def make_env(env_id: str, num_envs: int) -> gym.vector.VectorEnv:
    if ":" in env_id:
        module, env_id = env_id.split(":", 1)
        importlib.import_module(module)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # CartPole-v0 is flagged as out of date
        return gym.make_vec(env_id, num_envs=num_envs)


def train(parts: Parts, settings: Settings, seed: int,
          on_epoch: Callable[[int, float], None] | None = None) -> Result:
    """The essay's Algorithm 2 (REINFORCE with reward-to-go), stopping as soon as the criterion holds."""
    start = time.perf_counter()
    env = EpisodeReturns(make_env(settings.env_id, settings.num_envs))
    obs_space, act_space = env.single_observation_space, env.single_action_space
    obs_dim, num_actions = int(np.prod(obs_space.shape)), int(act_space.n)
    graph = tf.Graph()
    with graph.as_default():
        tf1.set_random_seed(seed)
        ph = _call("placeholders", parts.placeholders, obs_space, act_space)
        _check_placeholders(ph, obs_dim)
        # 1. Initialise pi_theta.
        pi = _call("policy", parts.policy, ph.obs, ph.act, num_actions, tuple(settings.hidden_sizes))
        _check_policy(pi)
        objective = _call("loss", parts.loss, pi.logp, ph.q_values, ph.mask)
        with _blame("loss"):
            checks.tensor("loss", objective, shape=(), dtype=tf.float32)
        try:
            step = _call("optimizer", parts.optimizer, objective, list(pi.variables), settings.lr)
        except PartError:
            _blame_missing_gradient(objective, pi)  # a loss or policy without a gradient path, not the optimizer
            raise
        if not isinstance(step, (tf.Operation, tf.Tensor)):
            raise PartError("optimizer", f"expected a graph op that takes a gradient step, got {type(step).__name__}")
        init = tf1.global_variables_initializer()
    # One thread for large ops; every op in the calling thread (-1), which keeps a call short.
    session = tf1.Session(graph=graph, config=tf1.ConfigProto(intra_op_parallelism_threads=1,
                                                               inter_op_parallelism_threads=-1))
    session.run(init)
    sample = session.make_callable(pi.action, [ph.obs])

    def act(obs: np.ndarray) -> np.ndarray:
        return sample(obs[:, None, :])[:, 0]

    collector = _call("collector", parts.collector, env, seed)
    with _blame("collector"):
        checks.attributes("collector", collector, (), ("collect",))
    history: list[float] = []
    best = -np.inf
    try:
        for epoch in range(settings.epochs):
            # 2. Sample {tau_i} by running pi_theta.
            trajectories = as_trajectories(_call("collector", collector.collect, act, settings.batch_size))
            if settings.checks:
                with _blame("collector"):
                    checks.trajectories(trajectories, obs_dim, where="collect()")
            batch = _call("batching", parts.batching, trajectories, obs_dim)
            if settings.checks:
                _check_batch(batch, len(trajectories), obs_dim)
            # 3. The reward-to-go of every step.
            weights = _call("returns", parts.returns, batch.rew, batch.mask, settings.gamma)
            if settings.checks:
                with _blame("returns"):
                    checks.weights(weights, batch.mask, where="weights")
            # 4-5. grad J ~ mean over steps of grad log pi(a_t|s_t) Q_t; theta <- theta + alpha grad J.
            session.run(step, {ph.obs: batch.obs, ph.act: batch.act, ph.q_values: weights, ph.mask: batch.mask})
            episodes = env.take()
            history.append(float(np.mean(episodes)) if episodes else float("nan"))
            if on_epoch is not None:
                on_epoch(epoch, history[-1])
            window = settings.criterion.window
            if len(history) >= window:
                average = float(np.mean(history[-window:]))
                best = max(best, average) if np.isfinite(average) else best
                if average >= settings.criterion.goal:
                    return Result(seed, True, epoch, average, history, time.perf_counter() - start)
    finally:
        session.close()
        env.close()
    return Result(seed, False, None, float(best) if np.isfinite(best) else float("nan"), history,
                  time.perf_counter() - start)


# --- honouring the signatures -----------------------------------------------------------------------------

def as_trajectories(items) -> list:
    """A collector's output as a list; each 5-item sequence (tuple, list, ...) as a :class:`Trajectory`.
    Anything else is left for the checks to name."""
    out = []
    for item in items:
        if isinstance(item, (list, tuple)) and len(item) == 5:
            item = Trajectory(*item)
        out.append(item)
    return out


def _blame_missing_gradient(objective, pi) -> None:
    """When no gradient reaches the policy variables, say which part cut the path (called only after the
    optimizer part failed, so a working graph gets no extra ops)."""
    variables = list(pi.variables)
    try:
        from_logp = tf.gradients(pi.logp, variables)
        from_loss = tf.gradients(objective, variables)
    except (LookupError, TypeError, ValueError):  # not differentiable at all: the optimizer's message stands
        return
    if all(g is None for g in from_logp):
        raise PartError("policy", "no gradient flows from policy.logp to policy.variables (is log pi computed "
                                  "from the variables, without tf.stop_gradient?)")
    if all(g is None for g in from_loss):
        raise PartError("loss", "no gradient reaches the policy variables: the loss must depend on logp "
                                "(stop_gradient belongs on the weights q_values, not on logp)")

def _call(part: str, fn: Callable, *args):
    """Call a part; an exception raised inside it names the part (a broken signature, not a TF trace)."""
    try:
        return fn(*args)
    except PartError:
        raise
    except checks.CheckError as exc:
        raise PartError(part, str(exc)) from None
    except Exception as exc:  # any failure inside a user's part is reported against that part
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise PartError(part, f"raised {type(exc).__name__}: {text}") from None


@contextlib.contextmanager
def _blame(part: str):
    """A CheckError raised on a part's output becomes a PartError naming the part."""
    try:
        yield
    except checks.CheckError as exc:
        raise PartError(part, str(exc)) from None


def _check_placeholders(ph, obs_dim: int) -> None:
    with _blame("placeholders"):
        checks.attributes("placeholders", ph, ("obs", "act", "q_values", "mask"))
        for name, shape, dtype in (("obs", (None, None, obs_dim), tf.float32), ("act", (None, None), tf.int32),
                                   ("q_values", (None, None), tf.float32), ("mask", (None, None), tf.float32)):
            checks.tensor(f"placeholders.{name}", getattr(ph, name), shape=shape, dtype=dtype)


def _check_policy(pi) -> None:
    with _blame("policy"):
        checks.attributes("policy", pi, ("logp", "action", "variables"))
        checks.tensor("policy.logp", pi.logp, shape=(None, None), dtype=tf.float32)
        checks.tensor("policy.action", pi.action, shape=(None, None), dtype=tf.int32)
    if not list(pi.variables) or not all(isinstance(v, tf.Variable) for v in pi.variables):
        raise PartError("policy", f"policy.variables: expected a non-empty list of tf.Variable, got "
                                  f"{[type(v).__name__ for v in pi.variables]}")


def _check_batch(batch, num_trajectories: int, obs_dim: int) -> None:
    with _blame("batching"):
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
