"""Named experiment presets: ``--config NAME`` starts from one of these, flags override fields."""
from __future__ import annotations

from blocs.config import Config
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
}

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


def get_preset(name: str) -> Config:
    try:
        return PRESETS[name]
    except KeyError:
        raise UsageError(f"unknown preset {name!r}; choose one of {', '.join(sorted(PRESETS))}") from None
