"""The essay's integration criterion, made robust: several seeds, a 5-epoch window, within 50 epochs."""
import numpy as np
import pytest

from agents import ReinforceAgent
from experiments.configs import get_preset

GOAL = 195.0
WINDOW = 5


def first_epoch_reaching(returns, goal=GOAL, window=WINDOW):
    """Last epoch of the first window whose moving average reaches ``goal``, or None."""
    averages = np.convolve(returns, np.ones(window) / window, mode="valid")
    hits = np.nonzero(averages >= goal)[0]
    return int(hits[0]) + window - 1 if len(hits) else None


def test_first_epoch_reaching_by_hand():
    assert first_epoch_reaching([195] * 5) == 4
    assert first_epoch_reaching([0, 200, 200, 200, 200, 200]) == 5
    assert first_epoch_reaching([300, 0, 0, 0, 0]) is None  # one lucky epoch is not enough
    assert first_epoch_reaching([194] * 50) is None


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(5))
def test_essay_cartpole_reaches_195_within_50_epochs(seed):
    config = get_preset("essay-cartpole").replace(seed=seed)
    assert config.epochs == 50 and config.gamma == 1.0 and config.reward_to_go
    with ReinforceAgent(config) as agent:
        rows = agent.train()
    returns = [row["return_mean"] for row in rows]
    reached = first_epoch_reaching(returns)
    best = np.convolve(returns, np.ones(WINDOW) / WINDOW, mode="valid").max()
    assert reached is not None, f"seed {seed}: best {WINDOW}-epoch average {best:.1f} < {GOAL} in 50 epochs"


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["cartpole-rtg-mean", "cartpole-rtg-value"])
@pytest.mark.parametrize("seed", range(3))
def test_baselines_reach_195_within_50_epochs(preset, seed):
    config = get_preset(preset).replace(seed=seed)
    with ReinforceAgent(config) as agent:
        rows = agent.train()
    returns = [row["return_mean"] for row in rows]
    reached = first_epoch_reaching(returns)
    best = np.convolve(returns, np.ones(WINDOW) / WINDOW, mode="valid").max()
    assert reached is not None, f"{preset} seed {seed}: best {WINDOW}-epoch average {best:.1f} < {GOAL}"
