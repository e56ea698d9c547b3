"""The contracts of the numpy parts returns and batching: their probes and their judges, which import no
TensorFlow (an exercise of either runs without it, in the solution's worker and in the command's process). The
collector's, the third numpy part, is :mod:`experiments.bisect_lab.collector_contract`."""
from __future__ import annotations

from typing import Callable

import numpy as np

from agents.reference import numpy_parts as reference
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


PROBES = {"returns": probe_returns, "batching": probe_batching}
"""Part -> its probe, run where the part is imported."""
JUDGES = {"returns": judge_returns, "batching": judge_batching}
"""Part -> its judge, run in the command's process."""
