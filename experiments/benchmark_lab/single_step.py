"""(d): the one-``sess.run``-per-single-env-step design, written out as the usual TF1 REINFORCE loop does it:
one env, one ``sess.run`` per env step, Python lists, then one update, with the agent's graph pieces and
hyperparameters."""
from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from blocs.errors import USER_ERRORS


class SingleStepGraph(NamedTuple):
    """The loop's graph: obs [None, obs_dim] fed one at a time for ``sample``, the batch at once for ``train_op``."""
    graph: object
    obs: object
    act: object
    weights: object
    sample: object
    train_op: object
    init: object


def build_graph(config, obs_dim: int, n_act: int) -> SingleStepGraph:
    """The agent's network, loss and optimizer blocs, with placeholders of their own."""
    from blocs.networks import mlp
    from blocs.optimizer import adam_train_op
    from blocs.tf1 import tf, tf1

    graph = tf.Graph()
    with graph.as_default():
        tf1.set_random_seed(config.seed)
        obs_ph = tf1.placeholder(tf.float32, [None, obs_dim], name="obs")
        act_ph = tf1.placeholder(tf.int32, [None], name="act")
        w_ph = tf1.placeholder(tf.float32, [None], name="weights")
        with tf1.variable_scope("policy") as scope:
            logits = mlp(obs_ph, config.hidden_sizes, config.activation, n_act)
        variables = tf1.get_collection(tf1.GraphKeys.TRAINABLE_VARIABLES, scope=scope.name + "/")
        sample = tf.squeeze(tf1.random.categorical(logits, 1), axis=1)
        logp = tf.reduce_sum(tf.one_hot(act_ph, n_act) * tf.nn.log_softmax(logits), axis=1)
        loss = -tf.reduce_mean(logp * w_ph)
        train_op = adam_train_op(loss, variables, config.lr).train_op
        init = tf1.global_variables_initializer()
    return SingleStepGraph(graph, obs_ph, act_ph, w_ph, sample, train_op, init)


def collect_batch(sess, g: SingleStepGraph, env, obs, batch_size: int, cap=None) -> tuple:
    """Whole episodes, one ``sess.run`` a step, until the batch holds ``batch_size`` steps; the next
    observation and the batch's observations, actions and reward-to-go weights (Python lists). ``cap`` (a
    :class:`blocs.collector.EpisodeCap`) stops an episode that does not end, as the collector does; a failure
    of the env's code is named in one line, as the collector names it."""
    from blocs.envs import env_failure
    batch_obs, batch_act, batch_w, ep_rews = [], [], [], []
    while True:
        batch_obs.append(obs)
        action = int(sess.run(g.sample, {g.obs: obs[None]})[0])
        try:
            obs, reward, terminated, truncated, _ = env.step(action)
        except USER_ERRORS as exc:  # noqa: BLE001 - the env's code failed (a stop by signal goes through)
            raise env_failure(env, "step()", exc) from None
        batch_act.append(action)
        ep_rews.append(reward)
        if terminated or truncated:
            batch_w += list(np.cumsum(ep_rews[::-1])[::-1])
            ep_rews = []
            try:
                obs, _ = env.reset()
            except USER_ERRORS as exc:  # noqa: BLE001 - the env's code failed (a stop by signal goes through)
                raise env_failure(env, "reset()", exc) from None
            if len(batch_obs) >= batch_size:
                return obs, batch_obs, batch_act, batch_w
        elif cap is not None and len(ep_rews) >= cap.steps:
            cap.check(len(ep_rews), False)


def bench_single_step(config, epochs: int, default_session: bool = False) -> dict:
    """The usual TF1 loop: one env, one ``sess.run`` per env step, Python lists, then one update.

    ``default_session`` uses TF's default session options (inter-op thread pool), as such loops usually do;
    otherwise the agent's (ops in the caller's thread).
    Same network, loss and optimizer blocs and the same hyperparameters as the agent; only the sampling
    design differs: obs [None, obs_dim] fed one at a time, lists appended per step, reward-to-go per episode.
    """
    from blocs.callables import session_config
    from blocs.collector import EpisodeCap
    from blocs.envs import make_env
    from blocs.tf1 import tf1

    env = make_env(config.env_id)
    g = build_graph(config, env.observation_space.shape[0], int(env.action_space.n))
    sess = tf1.Session(graph=g.graph, config=None if default_session else session_config(config.tf_threads))
    sess.run(g.init)
    obs, _ = env.reset(seed=config.seed)
    total_steps = 0
    sampling = 0.0
    start = time.perf_counter()
    for _ in range(epochs):
        t0 = time.perf_counter()
        obs, batch_obs, batch_act, batch_w = collect_batch(sess, g, env, obs, config.batch_size,
                                                           EpisodeCap.of(config.env_id, config.batch_size))
        sampling += time.perf_counter() - t0
        sess.run(g.train_op, {g.obs: np.array(batch_obs), g.act: np.array(batch_act),
                              g.weights: np.array(batch_w, np.float32)})
        total_steps += len(batch_obs)
    seconds = time.perf_counter() - start
    sess.close()
    env.close()
    return {"seconds": seconds, "epochs": epochs, "env_steps": total_steps, "sampling_seconds": sampling,
            "steps_per_second": total_steps / seconds}
