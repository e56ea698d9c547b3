"""The doctor's corpus of faults: broken set-ups modelled on real bugs, healthy runs and set-ups that look odd
but learn, each trained small into a run folder with the fault active, for the doctor to diagnose.

A fault is a patch of one project function while the run trains (the loss, the weights, the collector, the
update) or a change of the config or the env; ``expected`` is the cause id the doctor's top finding must
name, None for a run it must find healthy. ``python -m tests.doctor_corpus OUT [NAME...]`` trains them
into ``OUT`` and prints each run's return curve (how the measurements of docs/doctor.md were made).
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import sys
from typing import Callable

import numpy as np

from blocs.config import Config

BASE = Config(name="corpus", env_id="CartPole-v0", epochs=30, batch_size=1000, num_envs=8, seed=0, lr=2e-2,
              hidden_sizes=(32,), histogram_every=1000)
"""A small healthy CartPole run: about 3 s, and it reaches 195 within its 30 epochs."""
FAST_CARTPOLE = dict(batch_size=300, num_envs=2, hidden_sizes=(64,), activation="tanh", baseline="mean",
                     normalize_advantages=True, normalize_obs=True)
"""The fast-cartpole preset's set-up (experiments/presets/catalog.py) over :data:`BASE`."""


@contextlib.contextmanager
def patched(owner, name: str, make: Callable):
    """``owner.name`` replaced by ``make(original)`` while the block runs."""
    original = getattr(owner, name)
    setattr(owner, name, make(original))
    try:
        yield
    finally:
        setattr(owner, name, original)


def _weights_patch(transform):
    """The agent's weights function (reward-to-go or return) followed by ``transform(w, rew, mask)``."""
    from agents import reinforce

    def make(original):
        def weights(rew, mask, gamma, use_reward_to_go):
            return transform(original(rew, mask, gamma, use_reward_to_go), rew, mask).astype(np.float32)
        return weights
    return lambda: patched(reinforce.returns, "weights", make)


def _loss_sign():
    from agents import graph

    return patched(graph, "pseudo_loss", lambda original: lambda logp, q, *rest, **options:
                   original(logp, -q, *rest, **options))  # BUG: the minus sign lost


def _next_obs():
    from blocs.collector import Collector

    def after_step(self, v, next_obs):
        self._obs[v] = next_obs  # BUG: s_{t+1} stored with a_t
    return patched(Collector, "_after_step", lambda original: after_step)


def _mask_ignored():
    from agents.reinforce import ReinforceAgent

    def make(original):
        def update(self, batch, weights=None, recorded=None, histograms=False):
            n, t_max = batch.mask.shape
            obs, act, rew = batch.obs.copy(), batch.act.copy(), batch.rew.copy()
            for i, length in enumerate(batch.lengths):  # BUG: padding filled with the last step, counted as data
                obs[i, length:], act[i, length:], rew[i, length:] = obs[i, length - 1], act[i, length - 1], \
                    rew[i, length - 1]
            padded = dataclasses.replace(batch, obs=obs, act=act, rew=rew, mask=np.ones((n, t_max), np.float32),
                                         lengths=np.full(n, t_max, np.int64), returns=rew.sum(axis=1))
            return original(self, padded, self.weights(padded), recorded, histograms)
        return update
    return patched(ReinforceAgent, "update", make)


def _normaliser_counts_padding():
    from agents import reinforce

    def normalize(weights, mask):
        out = (weights - weights.mean()) / (weights.std() + 1e-8)  # BUG: mean and std over the padding too
        return (out * mask).astype(weights.dtype)
    return patched(reinforce, "normalize_advantages", lambda original: normalize)


def _shift(w, rew, mask):
    out = np.zeros_like(w)
    out[:, :-1] = w[:, 1:]  # BUG: a_t weighted by Q_{t+1}, the rewards shifted one step
    return out * mask


def _own_reward(w, rew, mask):
    return rew * mask  # BUG: Q_t read where Q_{t+1} is meant: each step weighted by its own reward only


def _batch_average(w, rew, mask):
    return w[mask > 0].mean() * mask  # BUG: one number for the whole batch instead of one per step


def _broadcast(w, rew, mask):
    real = w[mask > 0]  # [S]
    baseline = np.full((real.size, 1), real.mean())  # [S, 1]: the mean baseline as a column
    advantages = (real - baseline).mean(axis=1)  # BUG: [S] - [S, 1] is [S, S]; reduced on the wrong axis
    out = np.zeros_like(w)
    out[mask > 0] = advantages
    return out


def _no_epsilon(w, rew, mask):
    with np.errstate(divide="ignore", invalid="ignore"):
        return w / rew.sum(axis=1).std()  # BUG: no epsilon: Inf once every trajectory of a batch has one return


def _exponentiated(w, rew, mask):
    return np.exp(w) * mask  # BUG: exp of the reward-to-go: float32 overflows once a return passes 88


def _shuffled(w, rew, mask):
    order = np.random.default_rng(int(w.sum()) % 1000).permutation(len(w))
    return w[order] * mask  # BUG: trajectories' weights handed to other trajectories


def _front_padded(w, rew, mask):
    out = np.zeros_like(w)
    t_max = w.shape[1]
    for i, length in enumerate(mask.sum(axis=1).astype(int)):
        out[i, t_max - length:] = w[i, :length]  # BUG: weights right-aligned, steps left-aligned
    return out * mask


@dataclasses.dataclass(frozen=True)
class Case:
    name: str
    expected: str | None
    """The cause id the doctor's top finding must name; None: the run is healthy (no finding)."""
    summary: str
    changes: dict = dataclasses.field(default_factory=dict)
    patch: Callable | None = None
    """() -> a context manager active while the run trains."""
    fails: bool = False
    """The run stops with a failure (exit 3 in train); its folder is still diagnosed."""
    seed: int = 0
    """The seed it is trained on unless one is given: a fault that shows on some seeds only names one."""

    def config(self, seed: int | None = None) -> Config:
        return BASE.replace(seed=self.seed if seed is None else seed, **self.changes)


CASES = [
    Case("healthy", None, "the base set-up: CartPole-v0, 1000 steps a batch, lr 2e-2"),
    Case("loss-sign", "not-learning", "the pseudo-loss lost its minus sign", patch=_loss_sign),
    Case("next-obs", "not-learning", "s_{t+1} stored with a_t (the essay's silent bug)",
         {"fast_paths": False}, patch=_next_obs),
    Case("own-reward", "not-learning", "reward-to-go off by one: each step weighted by its own reward",
         patch=_weights_patch(_own_reward)),
    Case("rewards-shifted", None, "a_t weighted by Q_{t+1} (rewards one step late); on CartPole a constant "
                                  "baseline", patch=_weights_patch(_shift)),
    Case("batch-averaged", "not-learning", "the weights averaged over the batch instead of one per step",
         patch=_weights_patch(_batch_average)),
    Case("broadcast", "no-gradient", "[S] - [S, 1] broadcast to [S, S] and reduced on the wrong axis",
         patch=_weights_patch(_broadcast)),
    Case("shuffled", "not-learning", "trajectories' weights shuffled against their steps",
         patch=_weights_patch(_shuffled)),
    Case("front-padded", "not-learning", "weights right-aligned in their rows, the steps left-aligned",
         patch=_weights_patch(_front_padded)),
    Case("mask-ignored", "not-learning", "padding filled with the last step and the mask all ones",
         patch=_mask_ignored),
    Case("normaliser-padding", None, "advantages normalised with the padding counted",
         {"normalize_advantages": True}, patch=_normaliser_counts_padding),
    Case("value-not-fitting", "baseline-not-fitting", "a value baseline whose fit barely moves",
         {"baseline": "value", "value_lr": 1e-6}),
    Case("lr-10x", "learning-rate-too-high", "lr 0.2", {"lr": 0.2}),
    Case("lr-100x", "learning-rate-too-high", "lr 2.0", {"lr": 2.0}),
    Case("lr-100x-low", "learning-rate-too-low", "lr 2e-4", {"lr": 2e-4}),
    Case("no-signal-env", "not-learning", "an env whose reward ignores the action",
         {"env_id": "tests.doctor_envs:DoctorNoSignal-v0"}),
    Case("no-epsilon", "exploding-gradients", "weights divided by the batch's return spread, without an epsilon",
         patch=_weights_patch(_no_epsilon)),
    Case("exp-weights", "numerics", "the weights exponentiated: Inf once a return passes 88",
         patch=_weights_patch(_exponentiated), fails=True),
    Case("nan-reward", "numerics", "the env's reward turns NaN mid-run",
         {"env_id": "tests.doctor_envs:DoctorCartPoleNan-v0"}, fails=True),
    Case("reward-1e3-value", "reward-scale", "rewards x1e3 with a value baseline",
         {"env_id": "tests.doctor_envs:DoctorCartPole1e3-v0", "baseline": "value"}),
    Case("reward-1e4-adam", None, "rewards x1e4, no baseline: Adam normalises the step",
         {"env_id": "tests.doctor_envs:DoctorCartPole1e4-v0"}),
    Case("value-healthy", None, "a value baseline that fits", {"baseline": "value"}),
    Case("lr-5x", "learning-rate-too-high", "lr 0.1", {"lr": 0.1}),
    Case("lr-2x", None, "lr 0.05", {"lr": 0.05}),
    Case("full-return-small", "high-variance-gradient", "the full return, 500 steps a batch: learning too slowly, "
         "its gradient mostly noise", {"reward_to_go": False, "batch_size": 500}),
    Case("short-budget", "slow-but-learning", "the base set-up with 10 epochs: learning, its budget too short for "
         "the target (its gradient's signal-to-noise is healthy)", {"epochs": 10}),
    Case("lr-10x-low", "not-learning", "lr 2e-3: the return and the entropy move too little to be told from a "
                                       "bug from the records alone", {"lr": 2e-3}),
    Case("fast-lr-5x", "deterministic-too-early", "fast-cartpole's set-up at lr 0.05 (x5), 100 epochs: nearly "
         "deterministic by epoch 83 at a return of about 40", {**FAST_CARTPOLE, "lr": 0.05, "epochs": 100}, seed=107),
]
BY_NAME = {case.name: case for case in CASES}


def train(case: Case, folder: str, seed: int | None = None) -> str:
    """Train ``case`` on ``seed`` (its own by default) into a new run folder under ``folder`` with its fault
    active; the folder."""
    from blocs.errors import NumericsError, UserCodeError
    from experiments import runs
    from experiments.runs.training import Reporting

    import tests.doctor_envs  # noqa: F401  (registers the corpus's envs)

    config = case.config(seed).replace(name=case.name)
    run_dir = runs.create_run_dir(folder, case.name, f"seed{config.seed}")
    with case.patch() if case.patch else contextlib.nullcontext():
        trainer = runs.build_trainer(config)
        try:
            with runs.RunLock(run_dir):
                runs.train_in_folder(trainer, run_dir, checkpoints=runs.of_run(run_dir, config),
                                     reporting=Reporting(stream=io.StringIO(), progress_bar=False))
        except (NumericsError, UserCodeError):
            if not case.fails:
                raise
    return run_dir


def main(argv: list[str]) -> int:
    from experiments.runs.progress import read_rows

    out, names = argv[0], argv[1:] or [case.name for case in CASES]
    seeds = [None]
    if names and names[0].startswith("seeds="):
        seeds = [int(s) for s in names.pop(0)[6:].split(",")]
    for name in names or [case.name for case in CASES]:
        for seed in seeds:
            run_dir = train(BY_NAME[name], out, seed)
            rows = read_rows(run_dir)
            print(f"{name} seed {BY_NAME[name].config(seed).seed}: "
                  + " ".join(f"{r['return_mean']:.0f}" for r in rows), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
