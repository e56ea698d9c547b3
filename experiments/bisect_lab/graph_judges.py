"""The judges of the graph parts' contracts (loss, placeholders, optimizer, policy) and the inputs their probes
are given: what came back from the part, as plain data, compared with the right answers. They import no
TensorFlow; the probes, which build the part into a graph, are :mod:`experiments.bisect_lab.graph_probes`."""
from __future__ import annotations

import numpy as np

from experiments.bisect_lab.contract_base import ContractFailure, Report, Seen, close, expect, fmt, pair


# --- loss ---------------------------------------------------------------------------------------------------

PADDING_PROBE = 123.0
"""The log pi that the loss check puts on the padding steps: a loss that masks them does not change."""


LOSS_LOGP = np.array([[-0.5, -1.0, -2.0], [-0.3, -4.0, -4.0]], np.float32)
LOSS_Q = np.array([[2.0, 1.0, 7.0], [3.0, 9.0, 9.0]], np.float32)  # 7, 9 and 9 on padding
LOSS_MASK = np.array([[1, 1, 0], [1, 0, 0]], np.float32)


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

def judge_placeholders(seen: Seen, report: Report) -> None:
    seen.finish()


# --- optimizer ----------------------------------------------------------------------------------------------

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


# --- policy -------------------------------------------------------------------------------------------------

NUM_ACTIONS, DRAWS = 3, 6000


def policy_obs() -> np.ndarray:
    """The observations the policy's log-probabilities are read on; the probe and the judge each make them."""
    return np.random.default_rng(0).uniform(-1, 1, (2, 3, 4)).astype(np.float32)


def judge_policy(seen: Seen, report: Report) -> None:
    """The policy's signature on graph objects was checked where it ran; its log-probabilities and its sampled
    actions are judged here: log pi <= 0, pi(.|s) summing to 1 over the actions, actions drawn from pi(.|s)."""
    logps, sampled = (np.asarray(v) for v in seen.next())
    obs, num_actions = policy_obs(), NUM_ACTIONS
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
    check_sampling(report, obs[0, 0], np.exp(logps[:, 0, 0]), sampled, num_actions)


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


JUDGES = {"loss": judge_loss, "placeholders": judge_placeholders, "optimizer": judge_optimizer,
          "policy": judge_policy}
"""Part -> its judge, run in the command's process."""
