"""The probes of the graph parts' contracts (loss, placeholders, optimizer, policy): each builds the learner's
part into a graph of its own on the inputs of :mod:`experiments.bisect_lab.graph_judges`, checks there what
only graph objects show (a scalar tensor, placeholders, a graph op, a gradient for every variable) and records
what running it gave. This module imports TensorFlow: the stage's worker of a graph part imports it before the
learner's module (:func:`experiments.bisect_lab.contract_stage.stage_modules`)."""
from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np

from agents.reference import parts as reference
from blocs.tf1 import tf, tf1
from experiments.bisect_lab.contract_base import Probe, call_part, expect, from_part_error
from experiments.bisect_lab.graph_judges import (DRAWS, LOSS_LOGP, LOSS_MASK, LOSS_Q, NUM_ACTIONS, PADDING_PROBE,
                                                 policy_obs)


def probe_loss(fn: Callable, probe: Probe) -> None:
    """The loss's value and gradient on the probe, and its value with log pi changed on the padding."""
    logp0, q, mask = LOSS_LOGP, LOSS_Q, LOSS_MASK
    graph = tf.Graph()
    with graph.as_default():
        logp = tf1.Variable(logp0, name="logp")
        q_ph = tf1.placeholder(tf.float32, [None, None], name="q_values")
        mask_ph = tf1.placeholder(tf.float32, [None, None], name="mask")
        value = call_part("loss(logp, q_values, mask)", fn, tf.identity(logp), q_ph, mask_ph)
        expect(hasattr(value, "shape") and hasattr(value, "graph"),
                f"loss: expected a graph tensor, got {type(value).__name__}", "a graph tensor", type(value).__name__)
        expect(value.shape.rank == 0, f"loss: expected a scalar (rank 0), got shape {value.shape}",
                "a scalar (rank 0)", f"shape {value.shape}")
        probe.passed("a scalar tensor")
        (grad,) = tf.gradients(value, [logp])
        expect(grad is not None, "loss: expected a gradient with respect to logp, got None: no gradient reaches "
                                  "logp, so the loss must depend on it (stop_gradient belongs on q_values)",
                "a gradient with respect to logp", "None")
        with tf1.Session(graph=graph) as session:
            session.run(tf1.global_variables_initializer())
            feed = {q_ph: q, mask_ph: mask}
            got_value, got_grad = session.run([value, grad], feed)
            session.run(logp.assign(np.where(mask > 0, logp0, PADDING_PROBE).astype(np.float32)))
            padded_value = session.run(value, feed)
    probe.value((got_value, got_grad, padded_value))


def probe_placeholders(fn: Callable, probe: Probe) -> None:
    """Only graph objects to check, so all is checked where the part ran."""
    obs_space = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
    graph = tf.Graph()
    with graph.as_default():
        ph = call_part("placeholders(observation_space, action_space)", fn, obs_space, gym.spaces.Discrete(2))
        try:
            reference.check_placeholders(ph, 4)
        except reference.PartError as exc:
            raise from_part_error(exc, "part 'placeholders': ", "") from None
        probe.passed("obs [N, T, 4] float32, act [N, T] int32, q_values and mask [N, T] float32")
        for name in ("obs", "act", "q_values", "mask"):
            tensor = getattr(ph, name)
            expect(tensor.op.type == "Placeholder",
                    f"placeholders.{name}: expected a tf.compat.v1.placeholder (fed each update), got the output "
                    f"of an op of type {tensor.op.type}", "a tf.compat.v1.placeholder",
                    f"an op of type {tensor.op.type}")
            dims = tensor.shape.as_list()[:2]
            expect(dims == [None, None],
                    f"placeholders.{name}: expected unknown N and T ([None, None, ...]: every batch has its own "
                    f"number of trajectories and longest length), got {tensor.shape}", "[None, None, ...]",
                    str(tensor.shape))
    probe.passed("placeholders with N and T left open")


def probe_optimizer(fn: Callable, probe: Probe) -> None:
    graph = tf.Graph()
    with graph.as_default():
        theta = tf1.Variable([1.0, -2.0], name="theta")
        other = tf1.Variable([0.5], name="not_in_the_list")
        objective = tf.reduce_sum(tf.square(theta)) + tf.reduce_sum(tf.square(other))
        step = call_part("optimizer(loss, [theta], lr=0.1)", fn, objective, [theta], 0.1)
        expect(isinstance(step, (tf.Operation, tf.Tensor)),
                f"optimizer: expected a graph op that takes one step when run, got {type(step).__name__}",
                "a graph op", type(step).__name__)
        probe.passed("a graph op")
        with tf1.Session(graph=graph) as session:
            session.run(tf1.global_variables_initializer())
            before = session.run(objective)
            session.run(step)
            after, other_after = session.run([objective, other])
    probe.value((before, after, other_after))


def probe_policy(fn: Callable, probe: Probe) -> None:
    graph = tf.Graph()
    with graph.as_default():
        tf1.set_random_seed(0)
        ph = reference.placeholders(gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32),
                                    gym.spaces.Discrete(NUM_ACTIONS))
        pi = call_part("policy(obs, act, num_actions=3, hidden_sizes=(8,))", fn, ph.obs, ph.act, NUM_ACTIONS, (8,))
        try:
            reference.check_policy(pi)
        except reference.PartError as exc:
            raise from_part_error(exc, "part 'policy': ", "") from None
        probe.passed("logp [N, T] float32, action [N, T] int32 and a list of variables")
        grads = tf.gradients(pi.logp, list(pi.variables))
        missing = [v.name for v, g in zip(pi.variables, grads) if g is None]
        expect(not missing, f"policy: logp must depend on every variable in policy.variables: expected a "
                             f"gradient for every one, got none for {missing}", "a gradient for every one",
                f"none for {missing}")
        probe.passed("every variable gets a gradient from logp")
        init = tf1.global_variables_initializer()
        with tf1.Session(graph=graph) as session:
            session.run(init)
            obs = policy_obs()
            logps = np.stack([session.run(pi.logp, {ph.obs: obs, ph.act: np.full((2, 3), a, np.int32)})
                              for a in range(NUM_ACTIONS)])
            state = np.repeat(obs[:1, :1], DRAWS, axis=1)  # one state, drawn from `DRAWS` times
            sampled = session.run(pi.action, {ph.obs: state, ph.act: np.zeros((1, DRAWS), np.int32)})
    probe.value((logps, sampled))


PROBES = {"loss": probe_loss, "placeholders": probe_placeholders, "optimizer": probe_optimizer,
          "policy": probe_policy}
"""Part -> its probe, run where the part is imported."""
