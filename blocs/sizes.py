"""How large the agent's networks may be, checked from their sizes alone, before TensorFlow is imported: a
``--hidden 100000,100000`` is refused in a second, not after TensorFlow's import (:func:`check_network_sizes`,
called by ``experiments.runs.build_trainer`` as soon as the env's spaces are known, and by the agent itself)."""
from __future__ import annotations

from typing import Sequence

import gymnasium as gym

from blocs.envs import is_discrete
from blocs.errors import UsageError

MAX_PARAMETERS = 50_000_000
"""The most weights a network of the agent may have: 200 MB of float32, about 600 MB with Adam's two slots.
Checked from the sizes before anything is built, so ``--hidden 100000,100000`` is refused in one line instead of
failing inside TensorFlow (or allocating gigabytes)."""


def parameter_count(in_dim: int, hidden_sizes: Sequence[int], out_dim: int) -> int:
    """Weights and biases of :func:`mlp` from ``in_dim`` through ``hidden_sizes`` to ``out_dim``."""
    sizes = [in_dim, *hidden_sizes, out_dim]
    return sum(a * b + b for a, b in zip(sizes, sizes[1:]))


def check_size(flag: str, in_dim: int, hidden_sizes: Sequence[int], out_dim: int) -> None:
    """UsageError when the network would have more than :data:`MAX_PARAMETERS` parameters."""
    count = parameter_count(in_dim, hidden_sizes, out_dim)
    if count > MAX_PARAMETERS:
        raise UsageError(f"{flag} {','.join(map(str, hidden_sizes))}: the network would have {count:,} parameters, "
                         f"more than the {MAX_PARAMETERS:,} it may have (4 bytes each, three times over with "
                         f"Adam's slots); use smaller layers")


def check_network_sizes(config, observation_space: gym.Space, action_space: gym.Space) -> None:
    """UsageError when the policy (``--hidden``) or the value baseline's network (``--value-hidden``) of
    ``config`` would be too large for these spaces (already checked by ``blocs.envs.check_spaces``)."""
    obs_dim = int(observation_space.shape[0])
    out_dim = int(action_space.n) if is_discrete(action_space) else int(action_space.shape[0])
    check_size("--hidden", obs_dim, config.hidden_sizes, out_dim)
    if config.baseline == "value":
        check_size("--value-hidden", obs_dim, config.value_hidden_sizes, 1)
