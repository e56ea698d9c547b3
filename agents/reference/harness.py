"""The integration test the bisect runs: the reference's loop (:func:`train`, the essay's Algorithm 2) built
from one implementation per part (:class:`Parts`), with its settings and its pass criterion
(:class:`agents.reference.settings.Settings`); what one seed gave is a
:class:`~agents.reference.settings.Result`. Both are names of this module too.

The returns the criterion is judged on are counted by the harness on the environment itself
(:class:`EpisodeReturns`), not by any part, so a broken collector or batching cannot fool it. Every part's
output is checked (:mod:`agents.reference.parts`) and a failure inside a part is reported against it
(:class:`~agents.reference.numpy_parts.PartError`).
"""
from __future__ import annotations

import dataclasses
import time
from typing import Callable, NamedTuple

import gymnasium as gym
import numpy as np

from agents.reference.parts import (Collector, PartError, as_trajectories, batching, blame, check_batch,
                                    check_placeholders, check_policy, loss, optimizer, placeholders, policy,
                                    returns)
from agents.reference.settings import ALGORITHM, Result, Settings  # noqa: F401 - the harness's names too
from blocs import checks
from blocs.callables import SessionCallable
from blocs.errors import exception_line, stopped_by_signal
from blocs.envs import make_vector_env
from blocs.tf1 import tf, tf1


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


class EpisodeReturns(gym.vector.VectorWrapper):
    """Counts the return of every episode that ends, on the env itself, for the pass criterion."""

    def __init__(self, env: gym.vector.VectorEnv):
        super().__init__(env)
        self.completed: list[float] = []
        self.steps = 0
        self._running = np.zeros(env.num_envs)

    def reset(self, **kwargs):
        self._running[:] = 0.0
        return self.env.reset(**kwargs)

    def step(self, actions):
        obs, rew, terminated, truncated, info = self.env.step(actions)
        self.steps += self.num_envs
        self._running += rew  # the autoreset step pays 0, so it changes nothing
        for i in np.nonzero(terminated | truncated)[0]:
            self.completed.append(float(self._running[i]))
            self._running[i] = 0.0
        return obs, rew, terminated, truncated, info

    def take(self) -> list[float]:
        out, self.completed = self.completed, []
        return out


class Graph(NamedTuple):
    """The graph parts, built into a graph of their own."""

    graph: tf.Graph
    ph: object
    """The placeholders part's output."""
    pi: object
    """The policy part's output."""
    step: object
    """The optimizer part's op."""
    init: tf.Operation


def build_graph(parts: Parts, settings: Settings, env: gym.vector.VectorEnv, seed: int) -> Graph:
    """Placeholders, policy, loss and optimizer, in that order in a graph seeded with ``seed``, each part's
    output checked."""
    obs_space, act_space = env.single_observation_space, env.single_action_space
    graph = tf.Graph()
    with graph.as_default():
        tf1.set_random_seed(seed)
        ph = _call("placeholders", parts.placeholders, obs_space, act_space)
        check_placeholders(ph, int(np.prod(obs_space.shape)))
        pi = _call("policy", parts.policy, ph.obs, ph.act, int(act_space.n), tuple(settings.hidden_sizes))
        check_policy(pi)
        objective = _call("loss", parts.loss, pi.logp, ph.q_values, ph.mask)
        with blame("loss"):
            checks.tensor("loss", objective, shape=(), dtype=tf.float32)
        try:
            step = _call("optimizer", parts.optimizer, objective, list(pi.variables), settings.lr)
        except PartError:
            _blame_missing_gradient(objective, pi)  # a loss or policy without a gradient path, not the optimizer
            raise
        if not isinstance(step, (tf.Operation, tf.Tensor)):
            raise PartError("optimizer", f"expected a graph op that takes a gradient step, got {type(step).__name__}")
        init = tf1.global_variables_initializer()
    return Graph(graph, ph, pi, step, init)


def train(parts: Parts, settings: Settings, seed: int,
          on_epoch: Callable[[int, float], None] | None = None) -> Result:
    """The essay's Algorithm 2 (REINFORCE with reward-to-go), stopping as soon as its verdict is known: the
    criterion holds, or the run is below one of the criterion's floors."""
    start = time.perf_counter()
    env = EpisodeReturns(make_vector_env(settings.env_id, settings.num_envs))
    obs_dim = int(np.prod(env.single_observation_space.shape))
    # 1. Initialise pi_theta.
    g = build_graph(parts, settings, env, seed)
    session = _session(g)
    act = _acting(session, g)
    collector = _call("collector", parts.collector, env, seed)
    with blame("collector"):
        checks.attributes("collector", collector, (), ("collect",))
    history: list[float] = []
    best = -np.inf
    try:
        for epoch in range(settings.epochs):
            # 2. Sample {tau_i} by running pi_theta.
            trajectories = as_trajectories(_call("collector", collector.collect, act, settings.batch_size))
            batch = _checked_batch(parts, trajectories, obs_dim, settings.checks)
            # 3. The reward-to-go of every step.
            weights = _call("returns", parts.returns, batch.rew, batch.mask, settings.gamma)
            if settings.checks:
                with blame("returns"):
                    checks.weights(weights, batch.mask, where="weights")
            # 4-5. grad J ~ mean over steps of grad log pi(a_t|s_t) Q_t; theta <- theta + alpha grad J.
            session.run(g.step, {g.ph.obs: batch.obs, g.ph.act: batch.act, g.ph.q_values: weights,
                                 g.ph.mask: batch.mask})
            episodes = env.take()
            history.append(float(np.mean(episodes)) if episodes else float("nan"))
            if on_epoch is not None:
                on_epoch(epoch, history[-1])
            window = settings.criterion.window
            if len(history) >= window:
                average = float(np.mean(history[-window:]))
                best = max(best, average) if np.isfinite(average) else best
                if average >= settings.criterion.goal:
                    return Result(seed, True, epoch, average, history, time.perf_counter() - start, env.steps)
            below = settings.criterion.below_floor(epoch + 1, best)
            if below is not None:  # its verdict is known: the rest of the budget would be spent for nothing
                return _failed(seed, best, history, time.perf_counter() - start, env.steps, below)
    finally:
        session.close()
        env.close()
    return _failed(seed, best, history, time.perf_counter() - start, env.steps)


def _session(g: Graph):
    """The run's session, its variables initialised: one thread for large ops, every op in the calling thread
    (-1), which keeps a call short."""
    session = tf1.Session(graph=g.graph, config=tf1.ConfigProto(intra_op_parallelism_threads=1,
                                                                 inter_op_parallelism_threads=-1))
    session.run(g.init)
    return session


def _failed(seed: int, best: float, history: list, seconds: float, env_steps: int, below=None) -> Result:
    """A run that did not pass: at the end of its budget, or below the floor ``below``."""
    return Result(seed, False, None, float(best) if np.isfinite(best) else float("nan"), history, seconds,
                  env_steps, below)


def _acting(session, g: Graph) -> Callable[[np.ndarray], np.ndarray]:
    """The acting call, once per vector step, through TF's C++ callable (a plain ``session.run`` costs several
    times as much a call); it runs the same ops, so it samples the same actions."""
    sample = SessionCallable(session, [g.ph.obs], {"action": g.pi.action})

    def act(obs: np.ndarray) -> np.ndarray:
        return sample(np.asarray(obs, np.float32)[:, None, :])[0][:, 0]

    return act


def _checked_batch(parts: Parts, trajectories: list, obs_dim: int, check: bool):
    """The batching part on the collector's trajectories, both checked when ``check`` is on."""
    if check:
        with blame("collector"):
            checks.trajectories(trajectories, obs_dim, where="collect()")
    batch = _call("batching", parts.batching, trajectories, obs_dim)
    if check:
        check_batch(batch, len(trajectories), obs_dim)
    return batch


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
    except BaseException as exc:  # noqa: B902 - any failure inside a user's part is reported against it
        if stopped_by_signal(exc) or isinstance(exc, SystemExit):  # a stop; sys.exit: named by the run (run_one)
            raise
        raise PartError(part, f"raised {exception_line(exc)}") from None
