"""The epoch loop: collect a batch, weigh it, one update, report - with stop requests, timing and checkpoints.

:class:`Trainer` owns the vector env, its :class:`blocs.collector.Collector` and an agent
(:class:`agents.reinforce.ReinforceAgent`), and counts what a run has done (epochs, env steps, seconds).
``experiments.runs`` wraps it with the run folder's files; tests and tools use it directly.
"""
from __future__ import annotations

import contextlib
import time
from typing import Callable, Iterable

import gymnasium as gym
import numpy as np

from agents.reinforce import ReinforceAgent
from blocs import checks
from blocs.batch import PaddedBatch
from blocs.collector import Collector
from blocs.overlapped import OverlappedCollector
from blocs.config import Config
from blocs.criterion import Solved
from blocs.envs import close_env, make_vector_env
from blocs.errors import NumericsError, numerics_tensor
from blocs.metrics import batch_metrics, row_values
from blocs.tf1 import tf, tf1

EpochCallback = Callable[[dict, list], None]
"""Called after each epoch with the progress row and the serialized summaries of that epoch."""


class _StopRequested(Exception):
    """Raised inside collection when the caller asked to stop; the unfinished epoch is dropped."""


class Acting:
    """The agent's ``act`` for the collector, ``stop`` polled at every vector step; ``draw``, ``advance`` and
    ``poll`` let :class:`blocs.overlapped.OverlappedCollector` call the sampling stream out of order."""

    def __init__(self, agent: ReinforceAgent, stop: Callable[[], bool]):
        self.agent, self.stop = agent, stop
        self.draw, self.advance = agent.draw, agent.advance

    def poll(self) -> None:
        if self.stop():
            raise _StopRequested

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        self.poll()
        return self.agent.act(obs)


def reward_threshold(env) -> float | None:
    """The return at which the env's spec calls it solved (gymnasium's ``reward_threshold``), or None."""
    spec = getattr(env, "spec", None)
    threshold = getattr(spec, "reward_threshold", None)
    return None if threshold is None else float(threshold)


class Trainer:
    """Trains one agent on one vector env: ``env`` (default: ``make_vector_env(config.env_id, config.num_envs)``)
    is closed with the trainer, or at once if the agent cannot be built; ``session`` goes to the agent."""

    def __init__(self, config: Config, env: gym.vector.VectorEnv | None = None,
                 session: tf1.Session | None = None):
        self.env = env if env is not None else make_vector_env(config.env_id, config.num_envs)
        try:
            self.agent = ReinforceAgent(config, self.env.single_observation_space, self.env.single_action_space,
                                        session)
        except BaseException:
            self.env.close()
            raise
        self.config = self.agent.config
        collector = OverlappedCollector if self.config.fast_paths else Collector
        self.collector = collector(self.env, seed=config.seed)
        self.epoch, self.env_steps, self.train_seconds = 0, 0, 0.0
        self.solved = Solved(reward_threshold(self.env))  # Gym's criterion over the run's episodes
        self.completed_state = self.random_state()
        """:meth:`random_state` right after the last completed epoch (a dropped epoch is not in it)."""
        self.intact = True
        """The variables are those after the last completed epoch (what a stop by an error may save)."""

    def first_reset(self) -> None:
        """The first epoch's env reset, now (:meth:`blocs.collector.Collector.first_reset`): no number changes."""
        self.collector.first_reset()

    def train(self, epochs: int | None = None, callbacks: Iterable[EpochCallback] = (), *,
              checkpoints=None, should_stop: Callable[[], bool] | None = None) -> list[dict]:
        """Run epochs up to ``epochs`` in total (default: the config's); returns their progress rows.

        ``checkpoints`` (an ``agents.checkpoint_store.Checkpoints``) is offered each batch for ``best`` before the
        update and saves ``last`` after the epoch, with :attr:`completed_state`, so a resumed run gives the
        numbers of a run straight through. ``should_stop`` is polled at every vector step and between epochs:
        True returns after the last completed epoch (an epoch being collected is dropped, its random state
        rewound). A NaN or Inf in the logits, the loss or a gradient (with the checks on, in the batch or the
        weights too) raises :class:`NumericsError` before any variable changes.
        """
        total = self.config.epochs if epochs is None else epochs
        stop = should_stop if should_stop is not None else (lambda: False)
        callbacks = list(callbacks)
        rows = []
        while self.epoch < total and not stop():
            try:
                row, summaries = self._epoch(total, stop, checkpoints)
            except _StopRequested:
                self.set_random_state(self.completed_state)  # as if the dropped epoch never started
                break
            logged = time.perf_counter()
            for callback in callbacks:
                callback(row, summaries)
            self.train_seconds += time.perf_counter() - logged  # logging counts as training time
            rows.append(row)
            self.epoch += 1
            self.completed_state = self.random_state()
            self.intact = True
            if checkpoints is not None:
                checkpoints.after_epoch(self, total)
        return rows

    def _epoch(self, total: int, stop: Callable[[], bool], checkpoints) -> tuple[dict, list]:
        """One epoch of the essay's algorithm; returns its progress row and summaries."""
        t0 = time.perf_counter()
        with self._numerics_guard():
            batch = self.collector.collect(self.acting(stop), self.config.batch_size)  # N trajectories of pi
        t1 = time.perf_counter()
        with self._numerics_guard():
            weights = self.agent.weights(batch)  # reward-to-go (or return) minus the baseline
        t2 = time.perf_counter()
        if checkpoints is not None:
            checkpoints.offer_best(self, float(batch.returns.mean()))  # the parameters that sampled the batch
        t3 = time.perf_counter()
        recorded = {**batch_metrics(batch, t1 - t0), **weights.metrics}
        histograms = self.epoch == total - 1 or self.epoch % self.config.histogram_every == 0
        self.intact = False  # from here on the variables move
        with self._numerics_guard():
            update = self.agent.update(batch, weights, recorded, histograms)  # one gradient step
        recorded.update(update.metrics)
        t4 = time.perf_counter()
        self._check_finite(update.metrics)
        self.solved.observe(batch.returns, batch.lengths, self.env_steps)
        self.env_steps += batch.env_steps
        self.train_seconds += t4 - t0
        timings = dict(time_sampling=t1 - t0, time_weights=t2 - t1, time_update=t4 - t3)
        return self._row(batch, recorded, timings), update.summaries

    def acting(self, stop: Callable[[], bool] | None = None) -> "Acting":
        """What the collector calls: the agent's ``act``, polling ``stop`` first at every vector step."""
        return Acting(self.agent, stop if stop is not None else (lambda: False))

    def _row(self, batch: PaddedBatch, recorded: dict, timings: dict) -> dict:
        """One progress row: the epoch's counters, its metrics by key, the batch's steps and the timings."""
        return {"epoch": self.epoch, "env_steps": self.env_steps, **row_values(recorded),
                "seconds": self.train_seconds, "batch_steps": batch.env_steps, "vector_steps": batch.vector_steps,
                "idle_steps": batch.idle_steps, **timings, "return_last100": self.solved.mean_return,
                "solved_env_steps": self.solved.solved_at}

    def _check_finite(self, metrics: dict) -> None:
        values = {m.key: v for m, v in metrics.items()}
        if np.isfinite(values["loss"]) and np.isfinite(values["grad_norm"]):
            return
        if self.agent.checks:  # the graph checked the loss and each gradient: only their norm could overflow
            raise NumericsError(self.epoch, "optimizer/grad_norm", " (found after the update: the gradients were "
                                "finite, their norm overflowed)")
        raise NumericsError(self.epoch, "loss/pseudo_loss or its gradient",
                            " (found after the update: turn check_numerics on to stop before it)")

    @contextlib.contextmanager
    def _numerics_guard(self):
        """A failed ``check_numerics`` in the graph, or a failed finiteness check of the batch or the weights,
        as a NumericsError naming the epoch and the tensor."""
        try:
            yield
        except tf.errors.InvalidArgumentError as exc:
            tensor = numerics_tensor(exc.message)
            if tensor is None:
                raise
            raise NumericsError(self.epoch, tensor) from None
        except checks.CheckError as exc:
            if exc.expected != checks.FINITE:
                raise
            raise NumericsError(self.epoch, exc.where, f" ({exc.got})") from None

    def random_state(self) -> dict:
        """The state the next epoch starts from (JSON): the action sampler's counter, the env's generators and
        the last 100 episodes' returns. With a checkpoint's variables, all a run needs to continue exactly."""
        return {**self.agent.random_state(), "env": self.collector.random_state(), "episodes": self.solved.state()}

    def set_random_state(self, state: dict) -> None:
        """Continue from a saved :meth:`random_state`; the next epoch draws what it would have drawn then."""
        self.agent.set_random_state(state)
        self.collector.set_random_state(state["env"])
        self.solved = Solved.from_state(self.solved.threshold, state.get("episodes"))
        self.completed_state = self.random_state()

    def save(self, path: str) -> str:
        return self.agent.save(path)

    def restore(self, path: str) -> None:
        self.agent.restore(path)

    def close(self) -> None:
        self.agent.close()
        close_env(self.env)

    def __enter__(self) -> "Trainer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
