"""The REINFORCE agent: runs one graph (:func:`agents.graph.build_graph`) in its own ``tf.Graph`` and Session.

It acts, weighs a batch, takes the update step, saves and restores, and keeps the action sampler's random
state. It knows nothing about epochs: the loop that uses it is :class:`agents.trainer.Trainer`.
"""
from __future__ import annotations

from typing import NamedTuple

import gymnasium as gym
import numpy as np

from agents.checkpoint_store import check_checkpoint, first_line
from agents.graph import ReinforceGraph, build_graph
from blocs import checks, returns
from blocs.baselines import make_baseline, normalize_advantages
from blocs.batch import PaddedBatch
from blocs.callables import SessionCallable, session_config
from blocs.config import Config
from blocs.envs import check_spaces, is_discrete
from blocs.errors import CheckpointError
from blocs.metrics import batch_metrics
from blocs.sizes import check_network_sizes
from blocs.tf1 import tf, tf1


class Weights(NamedTuple):
    values: np.ndarray
    """[N, T] float32 weights of log pi(a_t|s_t): reward-to-go or full return, minus b, normalised if asked."""
    metrics: dict
    """{Metric: value} the baseline recorded while weighing (e.g. the mean b subtracted)."""


class Update(NamedTuple):
    metrics: dict
    """{Metric: value} of the graph: loss, entropy and gradient norm of the policy before the step, and the
    baseline's."""
    summaries: list
    """The serialized scalar summary (and the histograms, when asked for) of the step."""


class ReinforceAgent:
    """One ``tf.Graph`` and its ``Session``, built from a config and the single-env spaces.

    ``session`` may be given (for tests); it must belong to a fresh graph, which the agent fills. With
    ``REINFORCE_BLOCS_CHECKS=0`` in the environment the checks are off, and :attr:`config` says so.
    """

    def __init__(self, config: Config, observation_space: gym.Space, action_space: gym.Space,
                 session: tf1.Session | None = None):
        check_spaces(observation_space, action_space, config.env_id)
        self.discrete = is_discrete(action_space)
        check_network_sizes(config, observation_space, action_space)
        self.checks = checks.active(config.check_numerics)  # off: the checks are never called
        self.config = config if self.checks == config.check_numerics else config.replace(check_numerics=False)
        self.graph = session.graph if session is not None else tf.Graph()
        with self.graph.as_default():
            tf1.set_random_seed(config.seed)
            self.net: ReinforceGraph = build_graph(config, observation_space, action_space, make_baseline(config),
                                                   self.checks)
            self.saver = tf1.train.Saver(max_to_keep=2, name="saver")
            self.saved_variables = tf1.global_variables()
            init = tf1.global_variables_initializer()
        self.session = session if session is not None else tf1.Session(
            graph=self.graph, config=session_config(config.tf_threads))
        self.session.run(init)
        self.baseline = self.net.baseline
        self.baseline.start(self.session)
        self._sample_seed, self._sample_calls = config.seed, 0
        self._build_calls()

    def _build_calls(self) -> None:
        """The session calls of acting and learning, prepared once (:class:`blocs.callables.SessionCallable`)."""
        net = self.net
        self._sample = _sampler(self.session, net, self.discrete)
        self._update_feeds = [net.inputs.obs, net.inputs.act, net.inputs.q_values, net.inputs.mask,
                              *net.summaries.fed.values(), *self.baseline.feed_placeholders()]
        fetches = {**{m.key: tensor for m, tensor in net.metrics.items()}, "scalars": net.summaries.scalars}
        self._update = {histograms: SessionCallable(
            self.session, self._update_feeds,
            {**fetches, **({"histograms": net.summaries.histograms} if histograms else {})},
            targets=[net.optimizer.train_op]) for histograms in (False, True)}
        self._normalize = (SessionCallable(self.session, [net.inputs.obs, net.inputs.mask], {},
                                           targets=[net.normalizer.update]) if net.normalizer else None)

    # --- acting -------------------------------------------------------------------------------------------
    def act(self, obs_batch: np.ndarray) -> np.ndarray:
        """One action per row of ``obs_batch`` [n, obs_dim], sampled in the graph with one ``sess.run``."""
        actions = self.draw(obs_batch, 0)
        self._sample_calls += 1
        return actions

    def draw(self, obs_batch: np.ndarray, ahead: int) -> np.ndarray:
        """What the ``act`` call ``ahead`` calls from now draws for ``obs_batch``, without moving the sampling
        stream (:meth:`advance` does). Row i's action depends only on row i, the seed and i, so a caller may
        feed rows it does not use. Safe to call from another thread: the session call releases the GIL."""
        return self._sample(obs_batch, np.array([self._sample_seed, self._sample_calls + ahead], np.int64))

    def advance(self, calls: int) -> None:
        """Move the sampling stream on by ``calls`` ``act`` calls (after :meth:`draw` used them)."""
        self._sample_calls += calls

    def act_deterministic(self, obs_batch: np.ndarray) -> np.ndarray:
        """The most probable action per row."""
        obs = np.asarray(obs_batch, np.float32)[:, None, :]
        return self.session.run(self.net.actions.mode, {self.net.inputs.obs: obs})[:, 0]

    def action_probabilities(self, obs_batch: np.ndarray) -> np.ndarray:
        """Discrete actions only: pi(a|s) per row, [n, num_actions]."""
        head = self.net.policy
        logits = self.session.run(head.logits, {self.net.inputs.obs: obs_batch[:, None, :]})[:, 0]
        z = np.exp(logits - logits.max(axis=1, keepdims=True))
        return z / z.sum(axis=1, keepdims=True)

    def random_state(self) -> dict:
        """The action sampler's position (JSON-serialisable): with the variables, all acting depends on."""
        return {"sample_calls": self._sample_calls}

    def set_random_state(self, state: dict) -> None:
        """Continue the run's sampling stream from a saved :meth:`random_state`."""
        self.set_sampling_stream(self.config.seed, int(state["sample_calls"]))

    def set_sampling_stream(self, seed: int, position: int = 0) -> None:
        """Make the next ``act`` calls draw from stream ``seed`` at counter ``position`` (stateless sampling)."""
        self._sample_seed, self._sample_calls = seed, position

    # --- learning -----------------------------------------------------------------------------------------
    def weights(self, batch: PaddedBatch) -> Weights:
        """The essay's weights of log pi(a_t|s_t): the reward-to-go (or full return), minus the baseline (the
        optimal one acts later, on the gradient), normalised if the config says so."""
        raw = returns.weights(batch.rew, batch.mask, self.config.gamma, self.config.reward_to_go)
        weights = self.baseline.weights(raw, batch)
        metrics = self.baseline.batch_metrics(raw, weights, batch)
        if self.config.normalize_advantages:
            weights = normalize_advantages(weights, batch.mask)
        return Weights(weights.astype(np.float32), metrics)

    def update(self, batch: PaddedBatch, weights: Weights | None = None, recorded: dict | None = None,
               histograms: bool = False) -> Update:
        """One Adam step on the batch with its :meth:`weights` (computed here when not given).

        ``recorded`` ({Metric: value}) holds the Python-side numbers the summaries are fed: by default the
        batch's :func:`blocs.metrics.batch_metrics` (with no sampling time) and the baseline's.
        """
        weights = self.weights(batch) if weights is None else weights
        recorded = {**batch_metrics(batch, 0.0), **weights.metrics} if recorded is None else recorded
        if self.checks:
            checks.padded_batch(batch)
            checks.weights(weights.values, batch.mask)
        feed = {**self.net.inputs.feed(batch, weights.values), **self.baseline.feed(batch)}
        feed.update({placeholder: np.float32(recorded[m]) for m, placeholder in self.net.summaries.fed.items()})
        out = self._update[histograms].run(feed)
        if self._normalize is not None:  # after the step: the batch was sampled with the old statistics
            self._normalize(batch.obs, batch.mask)
        self.baseline.after_update(batch)
        metrics = {m: float(out[m.key]) for m in self.net.metrics}
        return Update(metrics, [out["scalars"]] + ([out["histograms"]] if histograms else []))

    # --- persistence --------------------------------------------------------------------------------------
    def save(self, path: str) -> str:
        """Write the variables (policy, Adam slots and any baseline or normaliser state) to a ``Saver``
        checkpoint at ``path``; no ``checkpoint`` state file, nothing deleted (that is
        :class:`agents.checkpoint_store.Checkpoints`' business)."""
        with self.graph.as_default():
            return self.saver.save(self.session, path, write_meta_graph=False, write_state=False)

    def restore(self, path: str) -> None:
        """Load a checkpoint written by :meth:`save`; CheckpointError if it is missing, corrupt or does not fit."""
        check_checkpoint(path, self.saved_variables)
        with self.graph.as_default():
            try:
                self.saver.restore(self.session, path)
            except (tf.errors.OpError, ValueError) as exc:
                raise CheckpointError(f"checkpoint {path!r} cannot be restored ({first_line(exc)}); "
                                      f"it is corrupt or truncated") from None

    def close(self) -> None:
        self.session.close()

    def __enter__(self) -> "ReinforceAgent":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _sampler(session: tf1.Session, net: ReinforceGraph, discrete: bool):
    """``(obs [n, D], seed) -> actions``: through ``sample_action/lean`` ([n, D] in the env's dtype, the same
    draws; :mod:`blocs.fast_paths`), else ``sample_action/action`` on [n, 1, D]."""
    lean = net.lean_acting
    if lean is None:
        plain = SessionCallable(session, [net.inputs.obs, net.inputs.sample_seed], {"action": net.actions.sampled})
        # The C++ callable wants the placeholder's dtype; some envs (MuJoCo) return float64 observations.
        return lambda obs, seed: plain(np.asarray(obs, np.float32)[:, None, :], seed)[0][:, 0]
    call, dtype = SessionCallable(session, [lean.obs, net.inputs.sample_seed], {"action": lean.sampled}), \
        lean.obs.dtype.as_numpy_dtype
    if discrete:
        return lambda obs, seed: call(np.asarray(obs, dtype), seed)[0][:, 0]
    return lambda obs, seed: call(np.asarray(obs, dtype), seed)[0]
