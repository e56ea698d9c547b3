"""REINFORCE with a TF1 graph: the essay's Algorithm 1 (full return) and Algorithm 2 (reward-to-go)."""
from __future__ import annotations

import contextlib
import time
from typing import Callable, Iterable

import gymnasium as gym
import numpy as np

from agents.callables import SessionCallable, session_config
from blocs import baselines, checks, returns
from blocs.batch import PaddedBatch
from blocs.collector import Collector
from blocs.config import Config
from blocs.errors import CheckpointError, NumericsError, UsageError, numerics_tensor
from blocs.envs import check_spaces, is_discrete, make_vector_env
from blocs.loss import pseudo_loss
from blocs.optimizer import adam_train_op
from blocs.normalizer import observation_normalizer
from blocs.placeholders import make_inputs
from blocs.per_trajectory import unflatten
from blocs.policy import (categorical_policy, gaussian_mode_action, gaussian_policy, mode_action,
                          sample_action, sample_gaussian_action)
from blocs.summaries import GRAPH_SCALARS, build_summaries
from blocs.tf1 import tf, tf1
from blocs.value import value_function

EpochCallback = Callable[[dict, list], None]
"""Called after each epoch with the progress row and the serialized summaries of that epoch."""

BASELINE_STATS = ("baseline_value", "explained_variance", "value_loss")
"""Keys a baseline adds to the update's stats and the progress row (not to progress.csv's columns)."""


class _StopRequested(Exception):
    """Raised inside collection when the caller asked to stop; the unfinished epoch is dropped."""


class ReinforceAgent:
    """Owns one ``tf.Graph`` and its ``Session``; builds the graph in a fixed order from bloc calls.

    ``env`` defaults to ``make_vector_env(config.env_id, config.num_envs)``; pass one to use your own.
    ``session`` may be given (for tests); it must belong to a fresh graph, which the agent fills.
    """

    def __init__(self, config: Config, session: tf1.Session | None = None,
                 env: gym.vector.VectorEnv | None = None):
        self.config = config
        self.env = env if env is not None else make_vector_env(config.env_id, config.num_envs)
        obs_space, act_space = self.env.single_observation_space, self.env.single_action_space
        check_spaces(obs_space, act_space, config.env_id)
        self.checks = checks.active(config.check_numerics)  # off: the checks are never called
        if config.baseline == "optimal" and not is_discrete(act_space):
            raise UsageError(f"baseline=optimal needs per-trajectory gradients, built for the categorical policy "
                             f"only; {config.env_id} has action space {act_space}: use baseline mean or value")
        self.graph = session.graph if session is not None else tf.Graph()
        with self.graph.as_default():
            tf1.set_random_seed(config.seed)
            self.inputs = make_inputs(obs_space, act_space)
            self.normalizer = (observation_normalizer(self.inputs.obs, self.inputs.mask)
                               if config.normalize_obs else None)
            policy_obs = self.normalizer.normalized if self.normalizer else self.inputs.obs
            self.discrete = is_discrete(act_space)
            if self.discrete:
                self.policy = categorical_policy(policy_obs, self.inputs.act, int(act_space.n),
                                                 config.hidden_sizes, config.activation,
                                                 check_numerics=self.checks, mask=self.inputs.mask)
                self.action = sample_action(self.policy.logits, self.inputs.sample_seed)
                self.mode = mode_action(self.policy.logits)
            else:
                self.policy = gaussian_policy(policy_obs, self.inputs.act, int(act_space.shape[0]),
                                              config.hidden_sizes, config.activation, config.log_std_init,
                                              mask=self.inputs.mask)
                self.action = sample_gaussian_action(self.policy.mean, self.policy.log_std, self.inputs.sample_seed)
                self.mode = gaussian_mode_action(self.policy.mean)
            self.loss = pseudo_loss(self.policy.logp, self.inputs.q_values, self.inputs.mask,
                                    self.policy.entropy, check_numerics=self.checks)
            # The optimal baseline acts on the gradient, so its scope comes before the optimizer's.
            self.optimal = self._build_optimal_baseline() if config.baseline == "optimal" else None
            self.optimizer = adam_train_op(self.loss.total, self.policy.variables, config.lr,
                                           gradients=self.optimal_gradients, check_numerics=self.checks)
            self.value = value_function(self.inputs.obs, self.inputs.mask, config.value_hidden_sizes,
                                        config.activation, config.value_lr) if config.baseline == "value" else None
            self.summaries = build_summaries(
                dict(zip(GRAPH_SCALARS, (self.loss.pseudo_loss, self.loss.entropy, self.optimizer.grad_norm))),
                self.policy.variables, self.inputs.act, self.inputs.q_values, self.inputs.mask,
                **self._baseline_summaries())
            self.saver = tf1.train.Saver(max_to_keep=2, name="saver")
            self.saved_variables = tf1.global_variables()
            init = tf1.global_variables_initializer()
        self.session = session if session is not None else tf1.Session(
            graph=self.graph, config=session_config(config.tf_threads))
        self.session.run(init)
        self._sample = SessionCallable(self.session, [self.inputs.obs, self.inputs.sample_seed],
                                       {"action": self.action})
        update_feeds = [self.inputs.obs, self.inputs.act, self.inputs.q_values, self.inputs.mask,
                        *self.summaries.fed.values()]
        update_fetches = {"loss": self.loss.pseudo_loss, "entropy": self.loss.entropy,
                          "grad_norm": self.optimizer.grad_norm, "scalars": self.summaries.scalars}
        if self.optimal is not None:
            update_fetches["baseline_value"] = self.optimal.mean_b
        if self.value is not None:
            update_feeds.append(self.value.targets)
            update_fetches.update(baseline_value=self.value.mean_prediction, value_loss=self.value.loss,
                                  explained_variance=self.value.explained_variance)
            value_feeds = [self.inputs.obs, self.inputs.mask]
            self._predict = SessionCallable(self.session, value_feeds, {"predictions": self.value.predictions})
            self._fit = SessionCallable(self.session, value_feeds + [self.value.targets], {},
                                        targets=[self.value.fit_op])
        self._update = {histograms: SessionCallable(
            self.session, update_feeds,
            {**update_fetches, **({"histograms": self.summaries.histograms} if histograms else {})},
            targets=[self.optimizer.train_op]) for histograms in (False, True)}
        self._normalize = (SessionCallable(self.session, [self.inputs.obs, self.inputs.mask], {},
                                           targets=[self.normalizer.update]) if self.normalizer else None)
        self._sample_seed = config.seed
        self._sample_calls = 0
        self.collector = Collector(self.env, seed=config.seed)
        self.baseline = baselines.make_baseline(config.baseline, trajectory_level=not config.reward_to_go,
                                                leave_one_out=config.baseline_leave_one_out,
                                                predict=self.predict_values if self.value is not None else None)
        self.epoch = 0
        self.env_steps = 0
        self.train_seconds = 0.0
        self._completed_state = self.random_state()

    # --- baselines (graph side) ----------------------------------------------------------------------------
    def _build_optimal_baseline(self) -> baselines.OptimalBaseline:
        optimal = baselines.optimal_baseline(self.policy.layers, self.policy.logp, self.inputs.mask,
                                             self.inputs.q_values, self.policy.variables,
                                             self.config.baseline_leave_one_out, rows=self.policy.rows)
        with tf1.name_scope("baseline/"):  # re-enter the scope: the gradient of the loss, same normaliser
            steps = tf.maximum(tf.reduce_sum(self.inputs.mask), 1.0)
            loss_gradient = tf.cast(-optimal.estimate_sum, tf.float32) / steps
            self.optimal_gradients = unflatten(loss_gradient, self.policy.variables)
        return optimal

    optimal_gradients = None
    """With baseline=optimal: d loss / d variable with the per-component baseline (else None)."""

    def _baseline_summaries(self) -> dict:
        if self.config.baseline == "mean":
            return {"extra_fed": ("baseline/value",)}
        if self.optimal is not None:
            return {"extra_graph": {"baseline/value": self.optimal.mean_b},
                    "extra_histograms": {"baseline/optimal_b": tf.cast(self.optimal.b, tf.float32)}}
        if self.value is not None:
            return {"extra_graph": {"baseline/value": self.value.mean_prediction,
                                    "baseline/explained_variance": self.value.explained_variance,
                                    "loss/value": self.value.loss},
                    "extra_histograms": {"value/predictions": tf.boolean_mask(self.value.predictions,
                                                                              self.inputs.mask > 0)}}
        return {}

    def predict_values(self, batch: PaddedBatch) -> np.ndarray:
        """[N, T] V(s_t) of the value net as it is now (baseline=value)."""
        return self._predict(batch.obs, batch.mask)[0]

    def value_targets(self, batch: PaddedBatch) -> np.ndarray:
        """The regression targets of the value fit: the reward-to-go, discounted by gamma."""
        return returns.reward_to_go(batch.rew, batch.mask, self.config.gamma).astype(np.float32)

    def fit_value(self, batch: PaddedBatch, targets: np.ndarray | None = None) -> None:
        """``value_iters`` full-batch Adam steps of V on the batch's reward-to-go."""
        targets = self.value_targets(batch) if targets is None else targets
        for _ in range(self.config.value_iters):
            self._fit(batch.obs, batch.mask, targets)

    # --- acting -------------------------------------------------------------------------------------------
    def act(self, obs_batch: np.ndarray) -> np.ndarray:
        """One action per row of ``obs_batch`` [n, obs_dim], sampled in the graph with one ``sess.run``."""
        seed = np.array([self._sample_seed, self._sample_calls], np.int64)
        self._sample_calls += 1
        # The C++ callable wants the placeholder's dtype; some envs (MuJoCo) return float64 observations.
        return self._sample(np.asarray(obs_batch, np.float32)[:, None, :], seed)[0][:, 0]

    def random_state(self) -> dict:
        """The random state the next epoch starts from (JSON-serialisable): the action sampler's counter and
        the env's generators. With the variables of a checkpoint it is all a run needs to continue exactly."""
        return {"sample_calls": self._sample_calls, "env": self.collector.random_state()}

    @property
    def completed_state(self) -> dict:
        """:meth:`random_state` as it was right after the last completed epoch (a dropped epoch is not in it)."""
        return self._completed_state

    def set_random_state(self, state: dict) -> None:
        """Continue from a saved :meth:`random_state`; the next epoch draws what it would have drawn then."""
        self._sample_seed = self.config.seed
        self._sample_calls = int(state["sample_calls"])
        self.collector.set_random_state(state["env"])
        self._completed_state = self.random_state()

    def set_sampling_stream(self, seed: int, position: int = 0) -> None:
        """Make the next ``act`` calls draw from stream ``seed`` at counter ``position`` (stateless sampling)."""
        self._sample_seed = seed
        self._sample_calls = position

    def act_deterministic(self, obs_batch: np.ndarray) -> np.ndarray:
        """The most probable action per row."""
        return self.session.run(self.mode, {self.inputs.obs: np.asarray(obs_batch, np.float32)[:, None, :]})[:, 0]

    def action_probabilities(self, obs_batch: np.ndarray) -> np.ndarray:
        """Discrete actions only: pi(a|s) per row, [n, num_actions]."""
        logits = self.session.run(self.policy.logits, {self.inputs.obs: obs_batch[:, None, :]})[:, 0]
        z = np.exp(logits - logits.max(axis=1, keepdims=True))
        return z / z.sum(axis=1, keepdims=True)

    # --- learning -----------------------------------------------------------------------------------------
    def raw_weights(self, batch: PaddedBatch) -> np.ndarray:
        """[N, T] float64: reward-to-go or full return, per the config, before any baseline."""
        return returns.weights(batch.rew, batch.mask, self.config.gamma, self.config.reward_to_go)

    def weights(self, batch: PaddedBatch) -> np.ndarray:
        """[N, T] float32 weights of log pi(a_t|s_t): reward-to-go or full return, minus the baseline
        (``optimal`` acts later, on the gradient), normalised if the config says so."""
        weights = self.baseline(self.raw_weights(batch), batch)
        if self.config.normalize_advantages:
            weights = baselines.normalize_advantages(weights, batch.mask)
        return weights.astype(np.float32)

    def update(self, batch: PaddedBatch, weights: np.ndarray | None = None, *, sample_seconds: float = 0.0,
               histograms: bool = False) -> dict:
        """One Adam step on the batch; returns the loss terms, the gradient norm and the epoch's summaries.

        Loss, entropy and gradient norm are those of the policy before the step (the one that sampled).
        """
        if weights is None:
            weights = self.weights(batch)
        if self.checks:
            checks.padded_batch(batch)
            checks.weights(weights, batch.mask)
        feed = self.inputs.feed(batch, weights)
        fed = batch_scalars(batch, sample_seconds)
        if self.config.baseline == "mean":  # the b subtracted, recomputed from the batch (weights may be scaled)
            raw = self.raw_weights(batch)
            fed["baseline/value"] = baselines.masked_mean(raw - self.baseline(raw, batch), batch.mask)
        if self.value is not None:  # V before this epoch's fit: the one that made the weights
            targets = self.value_targets(batch)
            feed[self.value.targets] = targets
        feed.update({self.summaries.fed[tag]: np.float32(value) for tag, value in fed.items()})
        out = self._update[histograms].run(feed)
        if self._normalize is not None:  # after the step: the batch was sampled with the old statistics
            self._normalize(batch.obs, batch.mask)
        if self.value is not None:
            self.fit_value(batch, targets)
        summaries = [out["scalars"]] + ([out["histograms"]] if histograms else [])
        stats = {"loss": float(out["loss"]), "entropy": float(out["entropy"]),
                 "grad_norm": float(out["grad_norm"]), "summaries": summaries}
        if "baseline/value" in fed:
            stats["baseline_value"] = fed["baseline/value"]
        stats.update({key: float(out[key]) for key in BASELINE_STATS if key in out})
        return stats

    def train(self, epochs: int | None = None, callbacks: Iterable[EpochCallback] = (), *,
              checkpoints=None, should_stop: Callable[[], bool] | None = None) -> list[dict]:
        """Run epochs up to ``epochs`` in total (default: the config's): collect, weigh, one update, report.

        The random state after each completed epoch is kept (:attr:`completed_state`) and saved with the
        ``last`` checkpoint, so training stopped after epoch k and resumed from that checkpoint gives the same
        numbers as training straight through.

        ``checkpoints`` (an ``agents.checkpoints.Checkpoints``) is offered each batch for ``best`` before the
        update and saves ``last`` after the epoch. ``should_stop`` is polled at every vector step and between
        epochs; when it answers True, training returns after the last completed epoch (an epoch being
        collected is dropped, and the random state goes back to where that epoch started).
        A NaN or Inf in the logits, the loss or a gradient (or, with the checks on, in the batch or the
        weights) raises :class:`NumericsError` before any variable changes. Returns the progress rows of the
        epochs run (the ``progress.csv`` columns).
        """
        total = self.config.epochs if epochs is None else epochs
        callbacks = list(callbacks)
        stop = should_stop if should_stop is not None else (lambda: False)

        def act(obs: np.ndarray) -> np.ndarray:
            if stop():
                raise _StopRequested
            return self.act(obs)

        rows = []
        while self.epoch < total and not stop():
            t0 = time.perf_counter()
            try:
                with self._numerics_guard():
                    batch = self.collector.collect(act, self.config.batch_size)
            except _StopRequested:
                self.set_random_state(self._completed_state)  # as if the dropped epoch never started
                break
            t1 = time.perf_counter()
            with self._numerics_guard():
                weights = self.weights(batch)
            t2 = time.perf_counter()
            if checkpoints is not None:
                checkpoints.offer_best(self, float(batch.returns.mean()))
            t2b = time.perf_counter()
            last = self.epoch == total - 1
            with self._numerics_guard():
                stats = self.update(batch, weights, sample_seconds=t1 - t0,
                                    histograms=last or self.epoch % self.config.histogram_every == 0)
            if not (np.isfinite(stats["loss"]) and np.isfinite(stats["grad_norm"])):
                raise NumericsError(self.epoch, "loss/pseudo_loss or its gradient",
                                    " (found after the update: turn check_numerics on to stop before it)")
            t3 = time.perf_counter()
            self.env_steps += batch.env_steps
            self.train_seconds += t3 - t0
            row = progress_row(self.epoch, self.env_steps, batch, stats, self.train_seconds)
            row.update(time_sampling=t1 - t0, time_weights=t2 - t1, time_update=t3 - t2b,
                       vector_steps=batch.vector_steps, idle_steps=batch.idle_steps)
            row.update({key: stats[key] for key in BASELINE_STATS if key in stats})
            for callback in callbacks:
                callback(row, stats["summaries"])
            self.train_seconds += time.perf_counter() - t3  # logging counts as training time
            rows.append(row)
            self.epoch += 1
            self._completed_state = self.random_state()
            if checkpoints is not None:
                checkpoints.after_epoch(self, total)
        return rows

    @contextlib.contextmanager
    def _numerics_guard(self):
        """Turn a failed ``check_numerics`` in the graph, or a failed finiteness check of the batch or the
        weights, into a NumericsError naming the epoch and the tensor."""
        try:
            yield
        except tf.errors.InvalidArgumentError as exc:
            tensor = numerics_tensor(exc.message)
            if tensor is None:
                raise
            raise NumericsError(self.epoch, tensor) from None
        except checks.CheckError as exc:
            where, _, rest = str(exc).partition(": expected finite values, got ")
            if not rest:
                raise
            raise NumericsError(self.epoch, where, f" ({rest})") from None

    # --- persistence --------------------------------------------------------------------------------------
    def save(self, path: str) -> str:
        """Write the variables (policy, Adam slots and any baseline or normaliser state) to a ``Saver``
        checkpoint at ``path``.

        No ``checkpoint`` state file is written and nothing is deleted: which checkpoints to keep is
        ``agents.checkpoints.Checkpoints``' business.
        """
        with self.graph.as_default():
            return self.saver.save(self.session, path, write_meta_graph=False, write_state=False)

    def restore(self, path: str) -> None:
        """Load a checkpoint written by :meth:`save`; CheckpointError if it is missing, corrupt or does not fit."""
        from agents.checkpoints import check_checkpoint, first_line

        check_checkpoint(path, self.saved_variables)
        with self.graph.as_default():
            try:
                self.saver.restore(self.session, path)
            except (tf.errors.OpError, ValueError) as exc:
                raise CheckpointError(f"checkpoint {path!r} cannot be restored ({first_line(exc)}); "
                                      f"it is corrupt or truncated") from None

    def close(self) -> None:
        self.session.close()
        self.env.close()

    def __enter__(self) -> "ReinforceAgent":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def batch_scalars(batch: PaddedBatch, sample_seconds: float) -> dict:
    """The Python-side summary values of a batch, keyed by TensorBoard tag."""
    return {
        "returns/average": float(batch.returns.mean()), "returns/max": float(batch.returns.max()),
        "returns/min": float(batch.returns.min()), "returns/std": float(batch.returns.std()),
        "episodes/length_average": float(batch.lengths.mean()), "episodes/count": float(batch.num_trajectories),
        "time/env_steps_per_second": batch.env_steps / sample_seconds if sample_seconds > 0 else 0.0,
    }


def progress_row(epoch: int, env_steps: int, batch: PaddedBatch, stats: dict, seconds: float) -> dict:
    """One ``progress.csv`` row (DESIGN.md's columns first)."""
    return {
        "epoch": epoch, "env_steps": env_steps, "trajectories": batch.num_trajectories,
        "return_mean": float(batch.returns.mean()), "return_std": float(batch.returns.std()),
        "return_min": float(batch.returns.min()), "return_max": float(batch.returns.max()),
        "length_mean": float(batch.lengths.mean()), "loss": stats["loss"], "entropy": stats["entropy"],
        "seconds": seconds, "grad_norm": stats["grad_norm"], "batch_steps": batch.env_steps,
    }
