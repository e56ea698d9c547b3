"""The essay's integration criterion, made robust: several seeds, a 5-epoch window, within 50 epochs."""
import numpy as np
import pytest

from agents.trainer import Trainer
from experiments.presets import first_epoch_reaching, get_preset

GOAL = 195.0
WINDOW = 5


def test_first_epoch_reaching_by_hand():
    assert first_epoch_reaching([195] * 5, GOAL, WINDOW) == 4
    assert first_epoch_reaching([0, 200, 200, 200, 200, 200], GOAL, WINDOW) == 5
    assert first_epoch_reaching([300, 0, 0, 0, 0], GOAL, WINDOW) is None  # one lucky epoch is not enough
    assert first_epoch_reaching([194] * 50, GOAL, WINDOW) is None


def assert_reaches_goal(preset: str, seed: int) -> None:
    """Train ``preset`` for its epochs on ``seed``; the 5-epoch moving average must reach GOAL."""
    config = get_preset(preset).replace(seed=seed)
    with Trainer(config) as trainer:
        rows = trainer.train()
    returns = [row["return_mean"] for row in rows]
    best = np.convolve(returns, np.ones(WINDOW) / WINDOW, mode="valid").max()
    assert first_epoch_reaching(returns, GOAL, WINDOW) is not None, \
        f"{preset} seed {seed}: best {WINDOW}-epoch average {best:.1f} < {GOAL} in {config.epochs} epochs"


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(5))
def test_essay_cartpole_reaches_195_within_50_epochs(seed):
    config = get_preset("essay-cartpole")
    assert config.epochs == 50 and config.gamma == 1.0 and config.reward_to_go
    assert_reaches_goal("essay-cartpole", seed)


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["cartpole-rtg-mean", "cartpole-rtg-value"])
@pytest.mark.parametrize("seed", range(3))
def test_baselines_reach_195_within_50_epochs(preset, seed):
    assert get_preset(preset).epochs == 50
    assert_reaches_goal(preset, seed)
