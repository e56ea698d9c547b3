"""Reward-to-go and full return against hand-computed numbers."""
import numpy as np
import pytest

from blocs.returns import full_return, reward_to_go, weights


def mask_of(lengths, t):
    return (np.arange(t)[None, :] < np.asarray(lengths)[:, None]).astype(np.float32)


def test_reward_to_go_discounted_by_hand():
    # t=2: 2; t=1: 0 + 0.5*2 = 1; t=0: 1 + 0.5*1 = 1.5
    out = reward_to_go(np.array([[1, 0, 2]]), np.ones((1, 3), np.float32), gamma=0.5)
    np.testing.assert_array_equal(out, [[1.5, 1.0, 2.0]])


def test_reward_to_go_undiscounted_padded():
    rew = np.array([[1, 0, 2], [3, 4, 0]])
    out = reward_to_go(rew, mask_of([3, 2], 3))
    np.testing.assert_array_equal(out, [[3, 2, 2], [7, 4, 0]])


def test_full_return_with_and_without_gamma():
    rew = np.array([[1, 0, 2], [3, 4, 0]])
    mask = mask_of([3, 2], 3)
    np.testing.assert_array_equal(full_return(rew, mask), [[3, 3, 3], [7, 7, 0]])
    # gamma 0.5: 1 + 0 + 0.25*2 = 1.5 ; 3 + 0.5*4 = 5
    np.testing.assert_array_equal(full_return(rew, mask, 0.5), [[1.5, 1.5, 1.5], [5, 5, 0]])


def test_float_rewards():
    rew = np.array([[0.5, -0.25, 1.75, 0.0]])
    mask = mask_of([3], 4)
    # exactly representable: 0.5 - 0.25 + 1.75 = 2.0 ; -0.25 + 1.75 = 1.5 ; 1.75
    np.testing.assert_array_equal(reward_to_go(rew, mask), [[2.0, 1.5, 1.75, 0.0]])
    # gamma 0.9: t2 = 1.75 ; t1 = -0.25 + 0.9*1.75 = 1.325 ; t0 = 0.5 + 0.9*1.325 = 1.6925
    np.testing.assert_allclose(reward_to_go(rew, mask, 0.9), [[1.6925, 1.325, 1.75, 0.0]], rtol=1e-12)


def test_large_integer_rewards_stay_exact():
    big = 2 ** 40
    rew = np.array([[big, 1, big]])
    out = reward_to_go(rew, np.ones((1, 3), np.float32))
    assert out[0, 0] == 2 * big + 1 and out[0, 1] == big + 1


def test_padding_is_zero_whatever_it_held():
    rew = np.array([[1.0, 2.0, 99.0, -7.0], [5.0, 11.0, 13.0, 17.0]])
    mask = mask_of([2, 4], 4)
    for gamma in (1.0, 0.7):
        for fn in (reward_to_go, full_return):
            out = fn(rew, mask, gamma)
            assert out[0, 2] == 0 and out[0, 3] == 0
            clean = fn(rew * mask, mask, gamma)
            np.testing.assert_array_equal(out, clean)
    np.testing.assert_array_equal(reward_to_go(rew, mask)[0, :2], [3.0, 2.0])


def test_long_discounted_trajectory_matches_direct_sum():
    rng = np.random.default_rng(0)
    rew = rng.normal(size=(3, 400))
    mask = mask_of([400, 250, 1], 400)
    out = reward_to_go(rew, mask, 0.99)
    for i, length in enumerate([400, 250, 1]):
        for t in (0, length // 2, length - 1):
            direct = sum(0.99 ** (k - t) * rew[i, k] for k in range(t, length))
            assert out[i, t] == pytest.approx(direct, rel=1e-10)


def test_weights_switch():
    rew = np.array([[1, 0, 2]])
    mask = np.ones((1, 3), np.float32)
    np.testing.assert_array_equal(weights(rew, mask, 1.0, True), [[3, 2, 2]])
    np.testing.assert_array_equal(weights(rew, mask, 1.0, False), [[3, 3, 3]])


def test_empty_time_axis():
    assert reward_to_go(np.zeros((2, 0)), np.zeros((2, 0), np.float32)).shape == (2, 0)
    assert full_return(np.zeros((2, 0)), np.zeros((2, 0), np.float32)).shape == (2, 0)
