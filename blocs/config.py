"""The one typed, frozen configuration of a REINFORCE run, validated on construction and saved as JSON: the
hyperparameters that decide its numbers and the run settings that may change when it is resumed."""
from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import math
from typing import Any, Mapping

from blocs.baselines.registry import REGISTRY, is_reference
from blocs.errors import ConfigError

ACTIVATIONS = ("tanh", "relu", "elu", "sigmoid", "identity")
INT64_MAX = 2 ** 63 - 1
"""Integer fields end up in int64 tensors and arrays (the seed in the sampler's stream): none may exceed it."""
MAX_LAYER_UNITS = 2 ** 31 - 1
"""A layer's size is an int32 dimension in the graph."""
BASELINES = tuple(REGISTRY)
"""The built-in baselines; ``package.module:factory`` names a user's (see :mod:`blocs.baselines`)."""
SEED_LIMIT = 2 ** 63
"""Seeds are below this: the graph and the action sampling take them as int64."""
LOG_STD_LIMIT = 20.0
"""``log_std_init`` lies in [-20, 20]: a standard deviation from 2e-9 to 5e8. Past it float32 overflows: exp()
above 88, the sampled actions' spread and the gradients of the mean (which scale with 1/std) well before."""


@dataclasses.dataclass(frozen=True)
class Hyperparameters:
    """The settings that decide a run's numbers: the same values (and seed) give the same rows, bit for bit on
    one machine. A resumed run must have them as its checkpoint was trained with them."""

    env_id: str = "CartPole-v0"
    """gymnasium id, or ``package.module:EnvName-v0`` to import a user's module first."""
    batch_size: int = 5000
    """Minimum number of env steps per batch; complete trajectories only, so a batch may overshoot; >= 1."""
    num_envs: int = 25
    """Number of sub-environments of the vector env that collects a batch; >= 1."""
    seed: int = 0
    """Seed of the graph, the env resets and the action sampling; >= 0 and < 2**63 (an int64)."""
    lr: float = 1e-2
    """Adam learning rate; > 0."""
    gamma: float = 1.0
    """Discount factor of the weights, in (0, 1]; 1 is the undiscounted essay setting."""
    hidden_sizes: tuple[int, ...] = (64,)
    """Units of each hidden layer of the policy MLP; at least one layer, each >= 1."""
    activation: str = "tanh"
    """Hidden-layer activation: one of tanh, relu, elu, sigmoid, identity."""
    reward_to_go: bool = True
    """Weight log pi(a_t|s_t) by the reward-to-go (True) or by the full trajectory return (False)."""
    log_std_init: float = -0.5
    """Initial log standard deviation of the Gaussian policy (Box actions only); in [-20, 20]."""
    normalize_obs: bool = False
    """Feed the policy observations normalised by a running mean/std (kept in the checkpoint)."""
    baseline: str = "none"
    """Subtracted from the weights: none, mean (batch average), optimal (per parameter), value (learned V), or package.module:factory for your own."""
    baseline_leave_one_out: bool = False
    """mean/optimal only: trajectory i's baseline is computed from the other trajectories (removes the O(1/N) bias)."""
    normalize_advantages: bool = False
    """Rescale the weights after the baseline to zero mean and unit std over the real steps of the batch."""
    entropy_coef: float = 0.0
    """Entropy bonus: the optimizer minimises the pseudo-loss minus this times the mean entropy of pi over the real steps; 0 (default) is the essay's plain loss; >= 0."""
    value_hidden_sizes: tuple[int, ...] = (64,)
    """Units of each hidden layer of the value MLP (baseline=value); at least one layer, each >= 1."""
    value_lr: float = 1e-2
    """Adam learning rate of the value fit (baseline=value); > 0."""
    value_iters: int = 25
    """Full-batch Adam steps of the value fit per epoch (baseline=value); >= 1."""
    check_numerics: bool = True
    """Graph-side NaN/Inf checks on the loss and Python-side shape/dtype assertions; off for speed (REINFORCE_BLOCS_CHECKS=0 in the environment also turns them off)."""
    tf_threads: int = 1
    """Threads of the TF session's large ops (ops themselves run in the caller's thread); 1 gives bit-exact CPU determinism; >= 1."""
    fast_paths: bool = True
    """Run the update on the real steps only, use the faster gradient of narrowing layers and the lean acting subgraph (blocs.fast_paths), and overlap the env with the policy (blocs.overlapped); the same numbers up to float rounding."""

    def __post_init__(self) -> None:
        for name in ("hidden_sizes", "value_hidden_sizes"):
            if isinstance(getattr(self, name), list):
                object.__setattr__(self, name, tuple(getattr(self, name)))
        _check_type(self)
        _require(self, "env_id", bool(self.env_id.strip()), "a gymnasium id such as CartPole-v0")
        _require(self, "batch_size", self.batch_size >= 1, ">= 1")
        _require(self, "num_envs", self.num_envs >= 1, ">= 1")
        _require(self, "seed", 0 <= self.seed < SEED_LIMIT, ">= 0 and < 2**63 (an int64)")
        _require(self, "lr", math.isfinite(self.lr) and self.lr > 0, "> 0 and finite")
        _require(self, "gamma", 0 < self.gamma <= 1, "in (0, 1]")
        _require(self, "hidden_sizes", _layers_ok(self.hidden_sizes), "at least one layer, each >= 1 and < 2**31")
        _require(self, "activation", self.activation in ACTIVATIONS, "one of " + ", ".join(ACTIVATIONS))
        _require(self, "log_std_init", math.isfinite(self.log_std_init) and abs(self.log_std_init) <= LOG_STD_LIMIT,
                 f"finite and in [-{LOG_STD_LIMIT:g}, {LOG_STD_LIMIT:g}] (a standard deviation exp(log_std) from "
                 f"2e-9 to 5e8; far beyond, float32 overflows)")
        _check_baseline(self)
        _require(self, "value_hidden_sizes", _layers_ok(self.value_hidden_sizes),
                 "at least one layer, each >= 1 and < 2**31")
        _require(self, "value_lr", math.isfinite(self.value_lr) and self.value_lr > 0, "> 0 and finite")
        _require(self, "value_iters", self.value_iters >= 1, ">= 1")
        _require(self, "tf_threads", self.tf_threads >= 1, ">= 1")
        _require(self, "entropy_coef", math.isfinite(self.entropy_coef) and self.entropy_coef >= 0,
                 ">= 0 and finite (0: no entropy bonus)")


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """The run's logistics: its name, its length, what it writes and how often. None changes a number of the
    epochs it trains, so each may change when the run is resumed (``--epochs`` to train longer, say)."""

    name: str = "custom"
    """Experiment name: the run folder goes under ``<logdir>/<name>/``."""
    epochs: int = 50
    """Number of training epochs (one batch and one gradient step each); >= 1."""
    histogram_every: int = 10
    """Write the histogram summaries every this many epochs (and on the last); >= 1."""
    checkpoint_every: int = 1
    """Save the ``last`` checkpoint every this many epochs (and on the last epoch or a stop); >= 1."""
    keep_checkpoints: int = 2
    """How many ``last`` and how many ``best`` checkpoints are kept on disk (older ones are deleted); >= 1."""
    record_every: int = 0
    """After epochs 0, K, 2K, ... and the last, play one episode of the current policy and record it (videos/ in the run folder, TensorBoard's Images); 0: off; >= 0. No training number changes."""
    record_deterministic: bool = False
    """Recorded episodes take the most probable action instead of sampling as the policy learns."""
    render_training: bool = False
    """Also show each recorded episode in a window (needs a display and record_every >= 1)."""

    def __post_init__(self) -> None:
        _check_type(self)
        _require(self, "name", bool(self.name) and "/" not in self.name and self.name not in (".", "..")
                 and not has_control_characters(self.name),
                 "a non-empty folder name without '/' or control characters")
        _require(self, "epochs", self.epochs >= 1, ">= 1")
        _require(self, "histogram_every", self.histogram_every >= 1, ">= 1")
        _require(self, "checkpoint_every", self.checkpoint_every >= 1, ">= 1")
        _require(self, "keep_checkpoints", self.keep_checkpoints >= 1, ">= 1")
        _require(self, "record_every", self.record_every >= 0, ">= 0 (0: no recording)")
        _require(self, "render_training", not self.render_training or self.record_every >= 1,
                 "False unless record_every >= 1 (it shows the recorded episodes)")


@dataclasses.dataclass(frozen=True)
class Config(RunSettings, Hyperparameters):
    """Every setting of a run: its :class:`Hyperparameters` and its :class:`RunSettings`, read as one flat
    record (``config.lr``, ``config.epochs``) and saved as one JSON object. Loading it rebuilds the same
    agent."""

    def __post_init__(self) -> None:
        Hyperparameters.__post_init__(self)
        RunSettings.__post_init__(self)
        _check_int_range(self)  # after the fields' own ranges, which say more

    @property
    def hyperparameters(self) -> Hyperparameters:
        """The part that decides the numbers."""
        return Hyperparameters(**{name: getattr(self, name) for name in HYPERPARAMETERS})

    @property
    def run_settings(self) -> RunSettings:
        """The part that may change on resume."""
        return RunSettings(**{name: getattr(self, name) for name in RUN_SETTINGS})

    def replace(self, **changes: Any) -> "Config":
        """A copy with some fields changed, validated again."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise ConfigError(f"unknown config field(s) {', '.join(unknown)}; known: {', '.join(field_names())}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["hidden_sizes"] = list(self.hidden_sizes)
        data["value_hidden_sizes"] = list(self.value_hidden_sizes)
        return data

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n"

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Config":
        """Build from a mapping holding every field exactly once (as written by :meth:`to_json`)."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"a config must be a JSON object, got {type(data).__name__}")
        names = set(field_names())
        unknown = sorted(set(data) - names)
        missing = sorted(names - set(data))
        if unknown:
            raise ConfigError(f"unknown config field(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}")
        missing = [name for name in missing if name not in ADDED_FIELDS]
        if missing:
            raise ConfigError(f"config is missing field(s) {', '.join(missing)}")
        return cls(**dict(data))

    @classmethod
    def from_json(cls, text: str) -> "Config":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"config is not valid JSON ({exc.msg} at line {exc.lineno})") from None
        return cls.from_dict(data)

    def describe(self) -> list[tuple[str, str, str]]:
        """(field, value, meaning) rows, for the TensorBoard text summary and the README."""
        data = self.to_dict()
        return [(f.name, json.dumps(data[f.name]), FIELD_DOCS.get(f.name, "")) for f in dataclasses.fields(self)]

    def markdown_table(self) -> str:
        """The rows of :meth:`describe` as a markdown table; a ``|`` in a cell (``pi(a_t|s_t)``) is escaped so
        that it does not end the cell."""
        def cell(text: str) -> str:
            return text.replace("|", "\\|")

        lines = ["| field | value | meaning |", "|---|---|---|"]
        lines += [f"| {name} | `{cell(value)}` | {cell(doc)} |" for name, value, doc in self.describe()]
        return "\n".join(lines)


HYPERPARAMETERS = tuple(f.name for f in dataclasses.fields(Hyperparameters))
"""The fields that decide a run's numbers."""
RUN_SETTINGS = tuple(f.name for f in dataclasses.fields(RunSettings))
"""The fields that may change between a checkpoint and its resume."""
ADDED_FIELDS = ("fast_paths", "record_every", "record_deterministic", "render_training", "entropy_coef")
"""Fields added after config.json files were first written: a file without them gets the default, which is
how those runs ran."""


def field_names() -> list[str]:
    return [f.name for f in dataclasses.fields(Config)]


def _layers_ok(sizes: tuple) -> bool:
    return len(sizes) >= 1 and all(1 <= h <= MAX_LAYER_UNITS for h in sizes)


def _check_baseline(config: Hyperparameters) -> None:
    _require(config, "baseline", config.baseline in REGISTRY or is_reference(config.baseline),
             "one of " + ", ".join(BASELINES) + ", or package.module:factory")
    entry = REGISTRY.get(config.baseline)  # a user's baseline is checked when it is loaded
    with_loo = [name for name, e in REGISTRY.items() if e.leave_one_out]
    _require(config, "baseline_leave_one_out",
             not (config.baseline_leave_one_out and entry and not entry.leave_one_out),
             "False unless baseline is " + " or ".join(with_loo))
    _require(config, "entropy_coef", not (config.entropy_coef > 0 and entry and entry.acts_on_gradient),
             f"0 with baseline={config.baseline}, which builds the policy gradient itself, without the bonus")
    _require(config, "normalize_advantages", not (config.normalize_advantages and entry and entry.acts_on_gradient),
             f"False with baseline={config.baseline}, which acts per parameter component, not on the per-step "
             f"weights")


def _require(config, field: str, ok: bool, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"invalid {field}={getattr(config, field)!r}: must be {allowed}")


def has_control_characters(text: str) -> bool:
    """Whether ``text`` holds a newline, tab, ESC or another control character (no place in a file name)."""
    return any(ord(c) < 32 or 127 <= ord(c) < 160 for c in text)


def _check_int_range(config) -> None:
    for f in dataclasses.fields(config):
        if f.type == "int":
            value = getattr(config, f.name)
            if not -INT64_MAX - 1 <= value <= INT64_MAX:
                raise ConfigError(f"invalid {f.name}={value!r}: must fit a 64-bit integer (below 2**63)")


_TYPES = {"str": (str,), "int": (int,), "float": (int, float), "bool": (bool,)}


def _check_type(config) -> None:
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if f.type == "tuple[int, ...]":
            ok = isinstance(value, tuple) and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
            expected = "a list of integers"
        else:
            kinds = _TYPES[f.type]
            ok = isinstance(value, kinds) and (f.type == "bool" or not isinstance(value, bool))
            expected = f"of type {f.type}"
        if not ok:
            raise ConfigError(f"invalid {f.name}={value!r}: must be {expected}")


def _field_docs() -> dict[str, str]:
    """Field docstrings, read from this module's source so they are written once."""
    docs = {}
    for part in (Hyperparameters, RunSettings):
        body = ast.parse(inspect.getsource(part)).body[0].body
        for node, following in zip(body, body[1:]):
            if isinstance(node, ast.AnnAssign) and isinstance(following, ast.Expr) \
                    and isinstance(following.value, ast.Constant):
                docs[node.target.id] = following.value.value
    return docs


FIELD_DOCS = _field_docs()
