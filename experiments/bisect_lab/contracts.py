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
from experiments.bisect_lab.collector_contract import judge_collector, probe_collector
from experiments.bisect_lab.policy_contract import judge_policy, probe_policy
from experiments.bisect_lab.contract_base import (ContractFailure, Probe, Report, Seen, call_part, close, expect,
                                                 fmt, from_part_error, pair)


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


RETURNS_REW = np.array([[1.0, 0.0, 2.0], [3.0, 7.0, 7.0]])  # row 1 has one real step; 7s on its padding
RETURNS_MASK = np.array([[1, 1, 1], [1, 0, 0]], np.float32)


def probe_returns(fn: Callable, probe: Probe) -> None:
    for gamma, text in ((0.5, "0.5"), (1.0, "1")):
        probe.value(call_part(f"returns(rew, mask, gamma={text})", fn, RETURNS_REW.copy(), RETURNS_MASK.copy(),
                              gamma))


def judge_returns(seen: Seen, report: Report) -> None:
    rew, mask = RETURNS_REW, RETURNS_MASK
    got = np.asarray(seen.next())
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
    got = np.asarray(seen.next())
    _check_rtg(got, rew, mask, 1.0, "gamma")
    report.passed.append("gamma is the argument's: [3, 2, 2] at gamma 1")


# --- batching -----------------------------------------------------------------------------------------------

BATCH_FIELDS = ("obs", "act", "rew", "mask")


def probe_batching(fn: Callable, probe: Probe) -> None:
    t0 = reference.Trajectory(np.array([[1, 1], [2, 2], [3, 3]], np.float32), np.array([1, 0, 1], np.int32),
                              np.array([1.0, 2.0, 3.0]), True, False)
    t1 = reference.Trajectory(np.array([[9, 9]], np.float32), np.array([1], np.int32), np.array([5.0]), False,
                              True)
    batch = call_part("batching(trajectories, obs_dim=2)", fn, [t0, t1], 2)
    _batch_signature(batch)
    probe.value({name: getattr(batch, name) for name in BATCH_FIELDS})


def _batch_signature(batch) -> None:
    """The batch's attributes, shapes and dtypes: checked on the part's own object where it ran, and again on
    the plain arrays it sent."""
    try:
        reference.check_batch(batch, 2, 2)
    except reference.PartError as exc:
        raise from_part_error(exc, "part 'batching': ", "batching: ") from None


def judge_batching(seen: Seen, report: Report) -> None:
    batch = reference.Batch(**seen.next())
    _batch_signature(batch)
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


LOSS_LOGP = np.array([[-0.5, -1.0, -2.0], [-0.3, -4.0, -4.0]], np.float32)
LOSS_Q = np.array([[2.0, 1.0, 7.0], [3.0, 9.0, 9.0]], np.float32)  # 7, 9 and 9 on padding
LOSS_MASK = np.array([[1, 1, 0], [1, 0, 0]], np.float32)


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


def judge_loss(seen: Seen, report: Report) -> None:
    inputs = f"logp {fmt(LOSS_LOGP)}, q_values {fmt(LOSS_Q)} and mask {fmt(LOSS_MASK)}"
    got_value, got_grad, padded_value = seen.next()
    _judge_loss(report, inputs, LOSS_LOGP, LOSS_Q, LOSS_MASK, got_value, got_grad, padded_value)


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


def judge_placeholders(seen: Seen, report: Report) -> None:
    seen.finish()


# --- optimizer ----------------------------------------------------------------------------------------------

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


def judge_optimizer(seen: Seen, report: Report) -> None:
    before, after, other_after = seen.next()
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


CHECKS = {"returns": (probe_returns, judge_returns), "batching": (probe_batching, judge_batching),
          "loss": (probe_loss, judge_loss), "placeholders": (probe_placeholders, judge_placeholders),
          "optimizer": (probe_optimizer, judge_optimizer), "policy": (probe_policy, judge_policy),
          "collector": (probe_collector, judge_collector)}
"""Part -> (its probe, run where the part is imported; its judge, run in the command's process)."""


def probe(part: str, fn: Callable, record: Probe | None = None) -> Probe:
    """Run the probe of ``part`` on ``fn`` into ``record`` (a new one if None): the record, ending at the first
    failure."""
    record = Probe() if record is None else record
    try:
        CHECKS[part][0](fn, record)
    except ContractFailure as exc:
        record.failed(exc)
    return record


def judge(part: str, entries: list, error: ContractFailure | None = None) -> Report:
    """The judge of ``part`` on a probe's record; ContractFailure at the first check that fails."""
    report = Report(part)
    seen = Seen(entries, report, error)
    try:
        CHECKS[part][1](seen, report)
        seen.finish()  # what the probe recorded after the last value the judge read (a thread's failure)
    except ContractFailure as exc:
        exc.passed = list(report.passed)
        raise
    return report


def check_contract(part: str, fn: Callable) -> Report:
    """Every contract check of ``part`` on ``fn`` in this process (the probe, then the judge on its record);
    ContractFailure at the first that fails."""
    record = probe(part, fn)
    return judge(part, record.entries, record.error)
