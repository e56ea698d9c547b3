"""Shared fixtures: small configs and agents on CartPole."""
import pytest

from blocs.config import Config


@pytest.fixture
def small_config():
    return Config(name="test", env_id="CartPole-v0", epochs=3, batch_size=400, num_envs=4, seed=7,
                  hidden_sizes=(8,), histogram_every=1)
