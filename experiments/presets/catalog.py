"""Named experiment presets: ``--config NAME`` starts from one of these, flags override fields."""
from __future__ import annotations

import dataclasses

import numpy as np

from blocs.config import Config
from blocs.criterion import WINDOW, Criterion
from blocs.errors import UsageError

PRESETS: dict[str, Config] = {
    # The essay's Algorithm 2: REINFORCE with reward-to-go, undiscounted, no baseline, on CartPole-v0,
    # 5000 steps per epoch for 50 epochs, tanh MLP and Adam; collection is vectorised.
    "essay-cartpole": Config(
        name="essay-cartpole", env_id="CartPole-v0", epochs=50, batch_size=5000, num_envs=25, seed=0,
        lr=1e-2, gamma=1.0, hidden_sizes=(64,), activation="tanh", reward_to_go=True),
    # The same with the full-trajectory return on every step (the essay's Algorithm 1), for comparison.
    "essay-cartpole-full-return": Config(
        name="essay-cartpole-full-return", env_id="CartPole-v0", epochs=50, batch_size=5000, num_envs=25,
        seed=0, lr=1e-2, gamma=1.0, hidden_sizes=(64,), activation="tanh", reward_to_go=False),
    # The environments people try next, each with the learning target of TARGETS below. Hyperparameters
    # chosen by measurement (docs/presets.md, "Presets with learning targets").
    "cartpole-v1": Config(
        name="cartpole-v1", env_id="CartPole-v1", epochs=100, batch_size=5000, num_envs=16, seed=0,
        lr=1e-2, gamma=1.0, hidden_sizes=(64,), activation="tanh", reward_to_go=True),
    "acrobot": Config(
        name="acrobot", env_id="Acrobot-v1", epochs=100, batch_size=5000, num_envs=16, seed=0,
        lr=1e-2, gamma=0.99, hidden_sizes=(64,), activation="tanh", reward_to_go=True),
    "lunarlander": Config(
        name="lunarlander", env_id="LunarLander-v3", epochs=100, batch_size=10000, num_envs=16, seed=0,
        lr=5e-3, gamma=0.99, hidden_sizes=(64, 64), activation="tanh", reward_to_go=True, normalize_obs=True),
    "inverted-pendulum": Config(
        name="inverted-pendulum", env_id="InvertedPendulum-v5", epochs=100, batch_size=5000, num_envs=16,
        seed=0, lr=1e-2, gamma=0.99, hidden_sizes=(64, 64), activation="tanh", reward_to_go=True,
        log_std_init=-0.5),
}

# Plain REINFORCE tuned for sample efficiency (docs/presets.md, "Solving CartPole in few env steps"): the
# reward-to-go, no learned critic; small batches, a per-step mean baseline, normalised weights and normalised
# observations. The epochs cover at least 48k (v0) and 80k (v1) env steps, more than any seed measured needs.
FAST = dict(num_envs=2, lr=0.01, gamma=1.0, hidden_sizes=(64,), activation="tanh", reward_to_go=True,
            baseline="mean", normalize_advantages=True, normalize_obs=True)
PRESETS["fast-cartpole"] = Config(name="fast-cartpole", env_id="CartPole-v0", epochs=160, batch_size=300, seed=0,
                                  **FAST)
PRESETS["fast-cartpole-v1"] = Config(name="fast-cartpole-v1", env_id="CartPole-v1", epochs=400, batch_size=200,
                                     seed=0, **FAST)

# Presets that differ from essay-cartpole only in the estimator, for comparing learning curves over seeds.
_ESSAY = PRESETS["essay-cartpole"]
for _name, _changes in (
        ("cartpole-rtg", {}),
        ("cartpole-rtg-mean", {"baseline": "mean"}),
        ("cartpole-rtg-value", {"baseline": "value"}),
        ("cartpole-full", {"reward_to_go": False}),
        ("cartpole-full-mean", {"reward_to_go": False, "baseline": "mean"}),
        ("cartpole-full-optimal", {"reward_to_go": False, "baseline": "optimal"})):
    PRESETS[_name] = _ESSAY.replace(name=_name, **_changes)


@dataclasses.dataclass(frozen=True)
class Target:
    """A learning target: the ``window``-epoch moving average of the batch mean return reaches ``threshold``
    within the preset's epochs, and, when ``max_env_steps`` is set, by then at most that many env steps.

    ``solve_median`` and ``solve_max`` hold a preset to Gym's criterion as well (the mean return of the last
    100 episodes reaches the env's threshold: a run's ``solved_env_steps``): over seeds, the median env steps
    to solve at most ``solve_median`` and every seed at most ``solve_max``."""

    threshold: float
    max_env_steps: int | None = None
    window: int = WINDOW
    solve_median: int | None = None
    solve_max: int | None = None

    @property
    def criterion(self) -> Criterion:
        return Criterion(self.threshold, self.window)


TARGETS: dict[str, Target] = {
    "essay-cartpole": Target(195.0),
    "essay-cartpole-full-return": Target(195.0),
    "cartpole-v1": Target(475.0),
    "acrobot": Target(-100.0),
    "lunarlander": Target(100.0, max_env_steps=2_000_000),
    "inverted-pendulum": Target(950.0),
    "fast-cartpole": Target(195.0, solve_median=25_000, solve_max=40_000),
    "fast-cartpole-v1": Target(475.0, solve_median=55_000, solve_max=80_000),
}
"""The learning target of each preset."""
TARGETS.update({name: Target(195.0) for name, preset in PRESETS.items()
                if name not in TARGETS and preset.env_id == "CartPole-v0"})  # the estimator presets


def epoch_reaching(rows, target: Target):
    """First epoch (of ``progress.csv``-style rows) at which ``target`` is met, or None."""
    epoch = target.criterion.first_epoch([row["return_mean"] for row in rows])
    if epoch is None or (target.max_env_steps is not None and rows[epoch]["env_steps"] > target.max_env_steps):
        return None
    return epoch


def first_epoch_reaching(returns, threshold: float, window: int = WINDOW):
    """Last epoch of the first ``window`` epochs whose mean reaches ``threshold``, or None."""
    return Criterion(threshold, window).first_epoch(returns)


def moving_average(returns, window: int = WINDOW) -> np.ndarray:
    """Trailing mean over up to ``window`` epochs (shorter at the start)."""
    return Criterion(None, window).moving_average(returns)


def get_preset(name: str) -> Config:
    try:
        return PRESETS[name]
    except KeyError:
        import difflib

        close = difflib.get_close_matches(name, list(PRESETS), n=1, cutoff=0.6)
        hint = f"did you mean {close[0]}? " if close else ""
        raise UsageError(f"unknown preset {name!r}; {hint}choose one of {', '.join(sorted(PRESETS))}") from None
