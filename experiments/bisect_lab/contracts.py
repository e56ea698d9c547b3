"""The exercises' contract checks: each part's signature and what it must compute, on small hand-made inputs
whose answers are known (:func:`check_contract`). The first failed check raises :class:`ContractFailure`; its
message shows the input that failed (the row of a batch, with its rewards and mask), what was expected and
what came, which always differ, and names the mistake where the answer shows which one it is."""
from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np

from agents.reference import parts as reference
from blocs.tf1 import tf, tf1
from experiments.bisect_lab.collector_contract import check_collector
from experiments.bisect_lab.contract_base import (ContractFailure, Report, call_part, close, expect, fmt,
                                                 from_part_error, pair)


def _first_wrong_row(got: np.ndarray, want: np.ndarray) -> int:
    return next(i for i in range(len(want)) if not close(got[i], want[i]))


# --- returns ------------------------------------------------------------------------------------------------

def _reward_to_go(rew: np.ndarray, mask: np.ndarray, gamma: float, mask_rewards: bool = True) -> np.ndarray:
    """The right answer (and, with ``mask_rewards=False``, the one a part gives that sums the padding's
    rewards into the real steps before it masks its output)."""
    q, running = np.zeros(rew.shape), np.zeros(rew.shape[0])
    for t in range(rew.shape[1] - 1, -1, -1):
        running = (rew[:, t] * mask[:, t] if mask_rewards else rew[:, t]) + gamma * running
        q[:, t] = running * mask[:, t]
    return q


def _row_input(rew, mask, i: int) -> str:
    return f"rew {fmt(rew[i])} and mask {fmt(mask[i])} (row {i})"


def _check_rtg(got, rew, mask, gamma: float, check: str) -> None:
    want = _reward_to_go(rew, mask, gamma)
    if close(got, want):
        return
    i = _first_wrong_row(got, want)
    expected, came = pair(want[i], got[i])
    leaked = _reward_to_go(rew, mask, gamma, mask_rewards=False)
    if close(got[i], leaked[i]) and not close(leaked[i], want[i]):
        raise ContractFailure(f"returns: padding leaked into a real step: for {_row_input(rew, mask, i)} at gamma "
                              f"{gamma:g} expected {expected}, got {came}, which sums the rewards of the padding "
                              f"(where mask is 0) into the real steps: multiply the rewards by the mask before "
                              f"the sum, not only the result", expected, came)
    if check == "rtg" and np.allclose(got[i][mask[i] > 0], got[i, 0]) and mask[i].sum() > 1:
        # one value on every real step: a return of the whole trajectory
        raise ContractFailure(f"returns: step t must be weighted by the rewards from t on (the reward-to-go), "
                              f"not the whole trajectory's return: for {_row_input(rew, mask, i)} at gamma "
                              f"{gamma:g} expected {expected}, got {came}", expected, came)
    if check == "gamma" and close(got, _reward_to_go(rew, mask, 0.5)):
        raise ContractFailure(f"returns: at gamma {gamma:g}, for {_row_input(rew, mask, i)} expected {expected}, "
                              f"got {came}, the answer at gamma 0.5: use the gamma argument, do not fix it",
                              expected, came)
    raise ContractFailure(f"returns: for {_row_input(rew, mask, i)} at gamma {gamma:g} expected Q = {expected} "
                          f"(Q_t = r_t + gamma Q_(t+1), 0 on padding), got {came}", expected, came)


def check_returns(fn: Callable, report: Report) -> None:
    rew = np.array([[1.0, 0.0, 2.0], [3.0, 7.0, 7.0]])  # row 1 has one real step; 7s on its padding
    mask = np.array([[1, 1, 1], [1, 0, 0]], np.float32)
    got = call_part(report, "returns(rew, mask, gamma=0.5)", fn, rew.copy(), mask.copy(), 0.5)
    got = np.asarray(got)
    expect(got.shape == rew.shape, f"returns: expected weights of shape {list(rew.shape)} like rew, got shape "
                                    f"{list(got.shape)}", str(list(rew.shape)), str(list(got.shape)))
    expect(got.dtype.kind == "f", f"returns: expected float weights, got dtype {got.dtype}", "float",
            str(got.dtype))
    report.passed.append("shape [N, T] and float dtype")
    if not np.all(got[mask == 0] == 0):
        i = next(i for i in range(len(got)) if np.any(got[i][mask[i] == 0] != 0))
        expected, came = pair(np.where(mask[i] > 0, got[i], 0.0), got[i])
        raise ContractFailure(f"returns: expected 0 on padding (where mask is 0): for {_row_input(rew, mask, i)} "
                              f"expected {expected}, got {came}: multiply the weights by the mask", expected, came)
    report.passed.append("zero on padding")
    _check_rtg(got, rew, mask, 0.5, "rtg")
    report.passed.append("the reward-to-go of [1, 0, 2] at gamma 0.5 is [1.5, 1, 2]")
    got = np.asarray(call_part(report, "returns(rew, mask, gamma=1)", fn, rew.copy(), mask.copy(), 1.0))
    _check_rtg(got, rew, mask, 1.0, "gamma")
    report.passed.append("gamma is the argument's: [3, 2, 2] at gamma 1")


# --- batching -----------------------------------------------------------------------------------------------

def check_batching(fn: Callable, report: Report) -> None:
    t0 = reference.Trajectory(np.array([[1, 1], [2, 2], [3, 3]], np.float32), np.array([1, 0, 1], np.int32),
                    np.array([1.0, 2.0, 3.0]), True, False)
    t1 = reference.Trajectory(np.array([[9, 9]], np.float32), np.array([1], np.int32), np.array([5.0]), False,
                              True)
    batch = call_part(report, "batching(trajectories, obs_dim=2)", fn, [t0, t1], 2)
    try:
        reference.check_batch(batch, 2, 2)
    except reference.PartError as exc:
        raise from_part_error(exc, "part 'batching': ", "batching: ") from None
    report.passed.append("obs [N, T, D] float32, act [N, T] int, rew [N, T] float, mask [N, T] float32")
    want_mask = [[1, 1, 1], [1, 0, 0]]
    expected, came = pair(want_mask, batch.mask)
    expect(close(batch.mask, want_mask),
            f"batching: expected mask {expected} for trajectories of lengths 3 and 1 (real steps first, then "
            f"padding), got {came}", expected, came)
    report.passed.append("the mask: 1 on real steps, then 0")
    for name, want in (("obs", [[[1, 1], [2, 2], [3, 3]], [[9, 9], [0, 0], [0, 0]]]),
                       ("act", [[1, 0, 1], [1, 0, 0]]), ("rew", [[1, 2, 3], [5, 0, 0]])):
        got = np.asarray(getattr(batch, name))
        expected, came = pair(want, got)
        expect(close(got, want), f"batching: expected {name} {expected} (each row's steps in order from its "
                                   f"start, zeros after its end, as the mask {fmt(want_mask)} says), got {came}",
                expected, came)
    report.passed.append("every row's steps from its start, aligned with the mask, zero-padded")


# --- loss ---------------------------------------------------------------------------------------------------

PADDING_PROBE = 123.0
"""The log pi that the loss check puts on the padding steps: a loss that masks them does not change."""


def check_loss(fn: Callable, report: Report) -> None:
    logp0 = np.array([[-0.5, -1.0, -2.0], [-0.3, -4.0, -4.0]], np.float32)
    q = np.array([[2.0, 1.0, 7.0], [3.0, 9.0, 9.0]], np.float32)  # 7, 9 and 9 on padding
    mask = np.array([[1, 1, 0], [1, 0, 0]], np.float32)
    inputs = f"logp {fmt(logp0)}, q_values {fmt(q)} and mask {fmt(mask)}"
    graph = tf.Graph()
    with graph.as_default():
        logp = tf1.Variable(logp0, name="logp")
        q_ph = tf1.placeholder(tf.float32, [None, None], name="q_values")
        mask_ph = tf1.placeholder(tf.float32, [None, None], name="mask")
        value = call_part(report, "loss(logp, q_values, mask)", fn, tf.identity(logp), q_ph, mask_ph)
        expect(hasattr(value, "shape") and hasattr(value, "graph"),
                f"loss: expected a graph tensor, got {type(value).__name__}", "a graph tensor", type(value).__name__)
        expect(value.shape.rank == 0, f"loss: expected a scalar (rank 0), got shape {value.shape}",
                "a scalar (rank 0)", f"shape {value.shape}")
        report.passed.append("a scalar tensor")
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
    _judge_loss(report, inputs, logp0, q, mask, got_value, got_grad, padded_value)


def _judge_loss(report: Report, inputs: str, logp0, q, mask, got_value, got_grad, padded_value) -> None:
    """The loss part's value and gradient on the probe, and its value with log pi changed on the padding."""
    want_grad = -mask * q / np.sum(mask)
    if not close(padded_value, got_value):
        expected, came = pair(got_value, padded_value)
        if np.isfinite(got_value) and not np.isfinite(padded_value):
            # The probe made the part overflow: say what was done and what came back, not a guessed fix.
            raise ContractFailure(
                f"loss: for {inputs}, the loss was {expected}; with log pi set to {PADDING_PROBE:g} on the padding "
                f"(where mask is 0) it came back {came}, where a loss that ignores the padding stays "
                f"{expected}: something your loss computes from logp overflows there before the mask can "
                f"cancel it", expected, came)
        raise ContractFailure(f"loss: changing log pi on the padding changed the loss from {expected} to {came} "
                              f"(for {inputs}, then log pi {PADDING_PROBE:g} where mask is 0): multiply by the "
                              f"mask so that padding counts for nothing", expected, came)
    report.passed.append("padding does not count")
    if not np.all(got_grad[mask == 0] == 0):
        expected, came = pair(np.zeros(int(np.sum(mask == 0))), got_grad[mask == 0])
        raise ContractFailure(f"loss: for {inputs}, the gradient with respect to logp on the padding steps "
                              f"should be {expected}, got {came}", expected, came)
    scale = np.sum(got_grad * want_grad) / np.sum(want_grad * want_grad)
    if scale < 0 and close(got_grad, scale * want_grad, atol=1e-4):
        expected, came = pair(-got_grad, got_grad)
        raise ContractFailure(f"loss: its gradient points the wrong way: for {inputs}, the gradient with respect "
                              f"to logp came back {came}, so a step that lowers the loss makes the actions with a "
                              f"positive weight less likely, where minimising it must make them more likely (a "
                              f"gradient of the other sign, {expected})", expected, came)
    if not (scale > 0 and close(got_grad, scale * want_grad, atol=1e-4)):
        expected, came = pair(want_grad, got_grad)
        raise ContractFailure(f"loss: for {inputs}, the gradient with respect to logp came back {came}: on the real "
                              f"steps it must be the same negative multiple of each step's weight in q_values "
                              f"(such as {expected}), so that each action's log pi moves by its weight", expected,
                              came)
    report.passed.append("its gradient weighs each real step by q_values and the padding by nothing")
    _judge_normaliser(report, inputs, mask, scale)


ACCEPTED_NORMALISERS = ("the number of real steps", "the number of trajectories")
"""What the loss may divide its sum over the real steps by: the real steps (the project's choice, so that the
step size does not grow with the batch's length) or the trajectories (the essay's 1/|D|). Both give the same
direction; one that counts the padding makes the step size depend on how the batch happens to be padded."""


def _judge_normaliser(report: Report, inputs: str, mask, scale: float) -> None:
    """The loss's normaliser, read off its gradient (``scale`` times the real-steps one), must be one of
    :data:`ACCEPTED_NORMALISERS`. Its value is not judged: only its gradient moves the parameters."""
    counts = {ACCEPTED_NORMALISERS[0]: float(np.sum(mask)), ACCEPTED_NORMALISERS[1]: float(mask.shape[0])}
    normaliser = float(np.sum(mask)) / scale
    chosen = [name for name, count in counts.items() if close(normaliser, count, atol=1e-3)]
    if not chosen:
        accepted = " or ".join(f"{count:g}" for count in counts.values())
        raise ContractFailure(
            f"loss: for {inputs}, the gradient has the right direction but a size that divides the real steps' "
            f"sum by {normaliser:.4g}, not by {accepted} (the number of real steps, or of trajectories): a "
            f"normaliser that counts the padding (or none) makes the step size depend on how the batch is padded",
            accepted, f"{normaliser:.4g}")
    report.passed.append(f"its gradient's size divides by {chosen[0]}")


# --- placeholders -------------------------------------------------------------------------------------------

def check_placeholders(fn: Callable, report: Report) -> None:
    obs_space = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
    graph = tf.Graph()
    with graph.as_default():
        ph = call_part(report, "placeholders(observation_space, action_space)", fn, obs_space, gym.spaces.Discrete(2))
        try:
            reference.check_placeholders(ph, 4)
        except reference.PartError as exc:
            raise from_part_error(exc, "part 'placeholders': ", "") from None
        report.passed.append("obs [N, T, 4] float32, act [N, T] int32, q_values and mask [N, T] float32")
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
    report.passed.append("placeholders with N and T left open")


# --- optimizer ----------------------------------------------------------------------------------------------

def check_optimizer(fn: Callable, report: Report) -> None:
    graph = tf.Graph()
    with graph.as_default():
        theta = tf1.Variable([1.0, -2.0], name="theta")
        other = tf1.Variable([0.5], name="not_in_the_list")
        objective = tf.reduce_sum(tf.square(theta)) + tf.reduce_sum(tf.square(other))
        step = call_part(report, "optimizer(loss, [theta], lr=0.1)", fn, objective, [theta], 0.1)
        expect(isinstance(step, (tf.Operation, tf.Tensor)),
                f"optimizer: expected a graph op that takes one step when run, got {type(step).__name__}",
                "a graph op", type(step).__name__)
        report.passed.append("a graph op")
        with tf1.Session(graph=graph) as session:
            session.run(tf1.global_variables_initializer())
            before = session.run(objective)
            session.run(step)
            after, other_after = session.run([objective, other])
    was, now = pair(before, after)
    expect(after < before, f"optimizer: one step must lower the loss (minimise it): on theta = [1, -2] "
                            f"(loss = sum(theta^2) + 0.5^2 = {was}) expected a loss below {was}, got {now}",
            f"below {was}", now)
    report.passed.append("one step lowers the loss")
    expected, came = pair([0.5], other_after)
    expect(close(other_after, [0.5]), f"optimizer: it changed a variable that was not in the list it was given: "
                                        f"expected not_in_the_list to stay {expected}, got {came} (minimise only "
                                        f"the variables given, var_list)", expected, came)
    report.passed.append("only the variables it is given change")


# --- policy -------------------------------------------------------------------------------------------------

def check_policy(fn: Callable, report: Report) -> None:
    num_actions, draws = 3, 6000
    graph = tf.Graph()
    with graph.as_default():
        tf1.set_random_seed(0)
        ph = reference.placeholders(gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32),
                                    gym.spaces.Discrete(num_actions))
        pi = call_part(report, "policy(obs, act, num_actions=3, hidden_sizes=(8,))", fn, ph.obs, ph.act, num_actions,
                   (8,))
        try:
            reference.check_policy(pi)
        except reference.PartError as exc:
            raise from_part_error(exc, "part 'policy': ", "") from None
        report.passed.append("logp [N, T] float32, action [N, T] int32 and a list of variables")
        grads = tf.gradients(pi.logp, list(pi.variables))
        missing = [v.name for v, g in zip(pi.variables, grads) if g is None]
        expect(not missing, f"policy: logp must depend on every variable in policy.variables: expected a "
                             f"gradient for every one, got none for {missing}", "a gradient for every one",
                f"none for {missing}")
        report.passed.append("every variable gets a gradient from logp")
        init = tf1.global_variables_initializer()
        with tf1.Session(graph=graph) as session:
            session.run(init)
            obs = np.random.default_rng(0).uniform(-1, 1, (2, 3, 4)).astype(np.float32)
            logps = np.stack([session.run(pi.logp, {ph.obs: obs, ph.act: np.full((2, 3), a, np.int32)})
                              for a in range(num_actions)])
            state = np.repeat(obs[:1, :1], draws, axis=1)  # one state, drawn from `draws` times
            sampled = session.run(pi.action, {ph.obs: state, ph.act: np.zeros((1, draws), np.int32)})
            state_probs = np.exp(logps[:, 0, 0])
    largest = fmt(logps.max(), 3)
    expect(np.all(logps <= 1e-6), f"policy: logp is log pi(a|s), a log-probability, so it must be <= 0; got "
                                   f"{largest}", "<= 0", largest)
    total = np.exp(logps).sum(axis=0)
    if not np.allclose(total, 1.0, atol=1e-4):
        n, t = np.argwhere(~np.isclose(total, 1.0, atol=1e-4))[0]
        expected, came = pair(1.0, total[n, t])
        raise ContractFailure(f"policy: pi(a|s) summed over the {num_actions} actions must be 1 in every state: "
                              f"in state obs[{n}, {t}] = {fmt(obs[n, t], 3)} expected {expected}, got {came} "
                              f"(log_softmax of the logits, not the logits)", expected, came)
    report.passed.append("pi(.|s) sums to 1 over the actions")
    check_sampling(report, obs[0, 0], state_probs, sampled, num_actions)


def check_sampling(report: Report, state: np.ndarray, state_probs: np.ndarray, sampled: np.ndarray,
                   num_actions: int) -> None:
    """The policy's actions drawn from one ``state`` lie in the action range and follow pi(.|s)."""
    draws = sampled.size
    got_range = f"{sampled.min()}..{sampled.max()}"
    expect(sampled.min() >= 0 and sampled.max() < num_actions,
            f"policy: sampled actions must lie in 0..{num_actions - 1}, got {got_range}", f"0..{num_actions - 1}",
            got_range)
    freq = np.bincount(sampled.ravel(), minlength=num_actions) / draws
    tolerance = 5 * np.sqrt(state_probs * (1 - state_probs) / draws) + 1e-3
    expected, came = pair(state_probs, freq)
    expect(np.all(np.abs(freq - state_probs) <= tolerance),
            f"policy: the sampled actions must follow pi(.|s): in state obs[0, 0] = {fmt(state, 3)} pi gives "
            f"{expected}, {draws} draws gave frequencies {came}", expected, came)
    report.passed.append("actions are sampled from pi(.|s)")


CHECKS = {"returns": check_returns, "batching": check_batching, "loss": check_loss,
          "placeholders": check_placeholders, "optimizer": check_optimizer, "policy": check_policy,
          "collector": check_collector}


def check_contract(part: str, fn: Callable) -> Report:
    """Every contract check of ``part`` on ``fn``; ContractFailure at the first that fails."""
    report = Report(part)
    try:
        CHECKS[part](fn, report)
    except ContractFailure as exc:
        exc.passed = list(report.passed)
        raise
    return report
