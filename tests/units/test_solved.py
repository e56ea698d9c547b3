"""Gym's "solved", episode by episode (blocs.criterion.Solved), against hand-computed numbers, and the trainer
that records it in every progress row and carries it over a resume."""
import math

from agents.trainer import Trainer
from blocs.criterion import SOLVED_EPISODES, Solved


def test_solved_at_the_episode_whose_last_100_reach_the_threshold():
    solved = Solved(195.0)
    solved.observe([200.0] * 99, [200] * 99, steps_before=0)
    assert solved.env_steps is None and solved.mean_return == 200.0  # 99 episodes: not yet 100
    # Episode 100 returns 190: the mean of 100 is (99 * 200 + 190) / 100 = 199.9 >= 195, at 99 * 200 + 190 steps
    # of the batch that follows 19,800 steps.
    solved.observe([190.0, 10.0], [190, 10], steps_before=19_800)
    assert solved.env_steps == 19_800 + 190
    assert math.isclose(solved.mean_return, (98 * 200 + 190 + 10) / 100)
    solved.observe([0.0] * 100, [5] * 100, steps_before=20_000)
    assert solved.env_steps == 19_990 and solved.mean_return == 0.0  # solved once, for good


def test_the_window_is_the_last_100_episodes_across_batches_and_a_low_one_delays_it():
    solved = Solved(100.0)
    solved.observe([0.0] + [101.0] * 99, [1] * 100, steps_before=0)  # mean 99.99: not solved
    assert solved.env_steps is None
    solved.observe([101.0], [7], steps_before=100)  # the 0 leaves the window: 101
    assert solved.env_steps == 107 and len(solved.returns) == SOLVED_EPISODES


def test_an_env_without_a_threshold_is_never_solved_and_the_state_round_trips():
    solved = Solved(None)
    solved.observe([1e9] * 150, [1] * 150, steps_before=0)
    assert solved.env_steps is None and math.isnan(solved.solved_at)
    again = Solved.from_state(None, solved.state())
    assert again.returns == solved.returns and again.env_steps is None
    assert Solved.from_state(195.0, None).returns == []  # a checkpoint written before the criterion was kept


def test_the_trainer_records_it_and_a_resume_continues_it(small_config):
    config = small_config.replace(epochs=6)
    with Trainer(config) as trainer:
        straight = trainer.train()
    assert trainer.solved.threshold == 195.0  # CartPole-v0's reward_threshold
    returns = []
    with Trainer(config) as first:
        for _ in range(3):
            first.train(first.epoch + 1)
            returns.append(list(first.solved.returns))
        state = first.completed_state
    with Trainer(config) as resumed:
        resumed.set_random_state(state)
        assert resumed.solved.returns == returns[-1]
    last100 = [row["return_last100"] for row in straight]
    assert all(0 < value < 200 for value in last100)
    assert all(math.isnan(row["solved_env_steps"]) for row in straight)  # 6 small epochs: far from solved
