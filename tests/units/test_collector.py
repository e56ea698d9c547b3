"""The collector against Counter-v0, whose observation is its own step counter; every rule is checked on the
plain loop and on the double-buffered one (blocs.overlapped, forced to overlap)."""
import gymnasium as gym
import numpy as np
import pytest

import tests.envs  # noqa: F401  (registers the counter envs)
from blocs.collector import Collector
from blocs.overlapped import OverlappedCollector
from tests.envs import reward_of


def parity_policy(obs: np.ndarray) -> np.ndarray:
    """Action = step counter mod 2: proves each action was chosen from the s_t stored with it."""
    return (obs[:, 0].astype(np.int64) % 2).astype(np.int32)


class OutOfOrder:
    """A policy as both collectors call it: ``policy(obs)`` (one call per vector step, in order) or
    ``draw(obs, ahead)``/``advance`` (the overlapped loop). ``fn(obs, call)`` may use the call's number."""

    def __init__(self, fn):
        self.fn, self.calls = fn, 0

    def __call__(self, obs):
        self.calls += 1
        return self.fn(obs, self.calls - 1)

    def draw(self, obs, ahead):
        return self.fn(obs, self.calls + ahead)

    def advance(self, calls):
        self.calls += calls

    def poll(self):
        pass


def overlapped(env, seed=None):
    collector = OverlappedCollector(env, seed=seed)
    collector.timed = False  # overlap every batch
    return collector


@pytest.fixture(params=["plain", "overlapped"])
def new_collector(request):
    return Collector if request.param == "plain" else overlapped


POLICY = OutOfOrder(lambda obs, call: parity_policy(obs))


def make(env_id="Counter-v0", n=4):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="sync")


def check_alignment(batch):
    batch.check()
    for i, length in enumerate(batch.lengths):
        obs, act, rew = batch.obs[i, :length], batch.act[i, :length], batch.rew[i, :length]
        # Starts at a reset observation and runs to its end: counter 0..L-1 with L the drawn length.
        np.testing.assert_array_equal(obs[:, 0], np.arange(length))
        assert obs[0, 1] == length, f"trajectory {i} is not complete: {length} steps of {obs[0, 1]}"
        np.testing.assert_array_equal(act, np.arange(length) % 2)  # a_t chosen from s_t
        np.testing.assert_array_equal(rew, reward_of(obs, act))  # r that followed (s_t, a_t)
        assert np.all(rew > 0), "an autoreset transition (reward 0) entered the batch"
        assert not np.any(batch.obs[i, length:]) and not np.any(batch.act[i, length:])


@pytest.mark.parametrize("n", [1, 3, 8])
def test_alignment_and_completeness(n, new_collector):
    collector = new_collector(make(n=n), seed=123)
    for batch_size in (1, 17, 200):
        batch = collector.collect(POLICY, batch_size)
        check_alignment(batch)
        assert batch.env_steps >= batch_size
        assert batch.terminated.all() and not batch.truncated.any()
        np.testing.assert_array_equal(batch.returns, batch.rew.sum(axis=1))


def test_single_env_stops_as_soon_as_the_budget_is_met(new_collector):
    collector = new_collector(make(n=1), seed=5)
    for batch_size in (10, 50, 333):
        batch = collector.collect(POLICY, batch_size)
        steps = batch.lengths
        # A new trajectory starts only while fewer than batch_size steps are done, so the batch is the
        # shortest prefix of episodes reaching the budget.
        assert steps.sum() >= batch_size > steps[:-1].sum()


def test_no_trajectory_starts_once_the_budget_is_met(new_collector):
    n, batch_size = 8, 40
    collector = new_collector(make(n=n), seed=9)
    batch = collector.collect(POLICY, batch_size)
    # Every sub-env starts one trajectory at the reset; all other starts need the budget unmet, so
    # the overshoot is below what the trajectories in flight can add.
    assert batch.env_steps < batch_size + n * tests.envs.MAX_LENGTH
    assert batch.num_trajectories >= n


def test_truncation_is_kept_apart_from_termination(new_collector):
    collector = new_collector(make("CounterTruncated-v0", n=4), seed=0)
    batch = collector.collect(POLICY, 300)
    assert batch.lengths.max() <= 4
    assert batch.truncated.any() and batch.terminated.any()
    drawn = batch.obs[:, 0, 1]
    # Both facts are kept as the env reported them: terminal when the drawn length was reached, truncated
    # when the time limit hit (both at once when the drawn length is exactly the limit).
    np.testing.assert_array_equal(batch.terminated, batch.lengths == drawn)
    np.testing.assert_array_equal(batch.truncated, batch.lengths == 4)
    assert np.any(batch.truncated & ~batch.terminated)
    for i, length in enumerate(batch.lengths):
        np.testing.assert_array_equal(batch.obs[i, :length, 0], np.arange(length))


def test_consecutive_batches_never_start_mid_episode(new_collector):
    # Many sub-envs and a small budget leave episodes in flight in idle sub-envs at the end of a batch.
    collector = new_collector(make(n=16), seed=1)
    for _ in range(5):
        check_alignment(collector.collect(POLICY, 5))


def test_one_policy_call_per_vector_step_with_all_observations():
    calls = []

    def policy(obs):
        calls.append(obs.shape)
        return parity_policy(obs)

    collector = Collector(make(n=5), seed=2)
    batch = collector.collect(policy, 60)
    assert len(calls) == batch.vector_steps
    assert all(shape == (5, 2) for shape in calls)
    assert batch.idle_steps == 5 * batch.vector_steps - batch.env_steps


def test_same_seed_same_batch(new_collector):
    a = new_collector(make(n=3), seed=42).collect(POLICY, 100)
    b = new_collector(make(n=3), seed=42).collect(POLICY, 100)
    np.testing.assert_array_equal(a.lengths, b.lengths)
    np.testing.assert_array_equal(a.obs, b.obs)


def test_buffers_grow_past_initial_capacity(new_collector):
    env = gym.make_vec("Counter-v0", num_envs=2, vectorization_mode="sync", max_length=700)
    batch = new_collector(env, seed=3).collect(POLICY, 2000)
    check_alignment(batch)
    assert batch.lengths.max() > 256


def test_random_state_round_trip_repeats_the_next_batch(new_collector):
    collector = new_collector(make(n=3), seed=11)
    collector.collect(POLICY, 30)
    state = collector.random_state()
    import json
    state = json.loads(json.dumps(state))  # as it is saved with a checkpoint
    first = collector.collect(POLICY, 30)
    other = new_collector(make(n=3), seed=99)
    other.set_random_state(state)
    again = other.collect(POLICY, 30)
    np.testing.assert_array_equal(first.lengths, again.lengths)
    np.testing.assert_array_equal(first.obs, again.obs)


def step_dependent_policy(obs, call):
    """Depends on the observation and on the call's number: a draw for the wrong vector step shows."""
    return ((obs[:, 0].astype(np.int64) + call * np.arange(1, len(obs) + 1)) % 2).astype(np.int32)


@pytest.mark.parametrize("n", [2, 5, 8])
def test_the_overlapped_loop_gives_the_plain_batch(n):
    plain, fast = OutOfOrder(step_dependent_policy), OutOfOrder(step_dependent_policy)
    a, b = Collector(make(n=n), seed=4), overlapped(make(n=n), seed=4)
    for batch_size in (7, 90, 90):
        x, y = a.collect(plain, batch_size), b.collect(fast, batch_size)
        for field in ("obs", "act", "rew", "mask", "lengths", "terminated", "truncated"):
            np.testing.assert_array_equal(getattr(x, field), getattr(y, field))
        assert (x.vector_steps, x.idle_steps) == (y.vector_steps, y.idle_steps)
        assert plain.calls == fast.calls  # the stream moved on by one call per vector step


def test_the_overlapped_loop_stores_raw_box_samples_and_clips_what_the_env_gets():
    env = gym.make_vec("BoxEcho-v0", num_envs=4, vectorization_mode="sync")
    wild = OutOfOrder(lambda obs, call: np.tile(np.array([[5.0, -3.0]], np.float32) * (call + 1), (len(obs), 1)))
    batch = overlapped(env, seed=0).collect(wild, 20)
    np.testing.assert_array_equal(batch.act[0, :2], [[5.0, -3.0], [10.0, -6.0]])  # the raw samples
    received = np.concatenate([sub.unwrapped.received for sub in env.envs])
    assert received[:, 0].max() <= 1.0 and received[:, 1].min() >= 0.0  # clipped copies reached the env


def test_the_overlapped_collector_times_both_loops_and_gives_the_same_batches():
    plain, fast = OutOfOrder(step_dependent_policy), OutOfOrder(step_dependent_policy)
    a, b = Collector(make(n=6), seed=8), OverlappedCollector(make(n=6), seed=8)
    for _ in range(3):
        np.testing.assert_array_equal(a.collect(plain, 50).obs, b.collect(fast, 50).obs)
    assert None not in b.seconds_per_step.values()  # the first batch plain, the second overlapped


def test_a_plain_act_function_gets_the_plain_loop():
    collector = overlapped(make(n=4), seed=2)
    check_alignment(collector.collect(parity_policy, 40))


def test_a_first_reset_taken_before_the_first_batch_changes_no_number_and_no_call(new_collector):
    """Training takes the first batch's reset early (an env whose reset fails is named before anything is
    written): the batches, the random state and the env's calls are those of a collector that did not."""
    import json

    early_env, late_env = make(n=4), make(n=4)
    early, late = new_collector(early_env, seed=5), new_collector(late_env, seed=5)
    state = json.dumps(early.random_state())
    early.first_reset()
    assert json.dumps(early.random_state()) == state  # a checkpoint taken now starts the same first batch
    early.first_reset()  # once only
    for batch_size in (30, 30):
        a, b = early.collect(POLICY, batch_size), late.collect(POLICY, batch_size)
        for field in ("obs", "act", "rew", "lengths"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert [sub.unwrapped.resets for sub in early_env.envs] == [sub.unwrapped.resets for sub in late_env.envs]
    early.first_reset()  # after a batch it does nothing: each batch resets the envs it steps
    assert [sub.unwrapped.resets for sub in early_env.envs] == [sub.unwrapped.resets for sub in late_env.envs]


def test_a_first_reset_is_dropped_when_another_random_state_is_set(new_collector):
    restored = new_collector(make(n=3), seed=11)
    restored.first_reset()
    reference = new_collector(make(n=3), seed=11)
    reference.collect(POLICY, 30)
    restored.set_random_state(reference.random_state())
    np.testing.assert_array_equal(restored.collect(POLICY, 30).obs, reference.collect(POLICY, 30).obs)


@pytest.mark.parametrize("env_id, message", [
    ("BrokenReset-v0", "env 'BrokenReset-v0': reset() raised RuntimeError: reset failed"),
    ("NanResetObservation-v0", "env 'NanResetObservation-v0': reset() returned NaN or Inf in 4 observation(s)"),
])
def test_a_first_reset_that_fails_names_the_env(new_collector, env_id, message):
    from blocs.errors import UserCodeError

    with pytest.raises(UserCodeError) as caught:
        new_collector(make(env_id), seed=0).first_reset()
    assert str(caught.value).startswith(message)


@pytest.mark.parametrize("env_id, message", [
    ("NanObservation-v0", r"env 'NanObservation-v0': (reset\(\) and )?step\(\) returned NaN or Inf in \d+ "
                          r"observation\(s\) of the batch; an env must return finite observations and rewards"),
    ("NanReward-v0", r"env 'NanReward-v0': step\(\) returned NaN or Inf in \d+ reward\(s\) of the batch; an env "
                     r"must return finite observations and rewards"),
])
def test_nan_observations_or_rewards_are_the_env_s_broken_promise(new_collector, env_id, message):
    from blocs.errors import UserCodeError

    collector = new_collector(make(env_id, n=2), seed=0)
    with pytest.raises(UserCodeError, match=message):
        for _ in range(10):  # NaN from the env's 41st step on
            collector.collect(POLICY, 20)


def test_nan_box_actions_are_the_policy_s_not_the_env_s(new_collector):
    """A NaN or Inf sampled action is a NaN/Inf stop naming the policy, before the env gets it."""
    from blocs.checks import CheckError

    nan = OutOfOrder(lambda obs, call: np.full((len(obs), 2), np.nan, np.float32))
    with pytest.raises(CheckError, match="policy/sampled actions: expected finite values, got a NaN or Inf Box"):
        new_collector(gym.make_vec("BoxEcho-v0", num_envs=2, vectorization_mode="sync"), seed=0).collect(nan, 10)
