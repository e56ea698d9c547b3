"""What a sweep runs, as pure data: the seeds, the ``--grid`` of config values, and their product as
:class:`RunSpec` (one run, its variant folder and seed)."""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import os

from blocs.config import SEED_LIMIT, Config, field_names
from blocs.errors import UsageError
from experiments.cli.arguments import config_field, flag_spellings, parse_field_value
from experiments.runs.hparams import config_hparams

NO_GRID_VARIANT = "base"
"""Variant folder name of a sweep without ``--grid``."""
NOT_IN_GRID = ("name", "seed")
"""Set by ``--name`` and ``--seeds`` instead."""
LIST_VALUES = ";"
"""Separates the values of a list field in ``--grid`` (its elements are separated by commas, as on its flag)."""
MAX_RUNS = 10_000
"""The most runs one sweep may have (seeds x grid combinations); more is refused before anything is built."""


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0-4,7"`` -> ``(0, 1, 2, 3, 4, 7)``; each seed once, in the given order; at most :data:`MAX_RUNS`
    seeds (counted before any list is built)."""
    ranges = []
    try:
        for part in (p.strip() for p in text.split(",")):
            if not part:
                continue
            first, dash, last = part.partition("-")
            low, high = int(first), int(last) if dash else int(first)
            if low < 0 or high < low or high >= SEED_LIMIT:
                raise ValueError
            ranges.append((low, high))
    except ValueError:
        raise UsageError(f"--seeds {text!r}: expected seeds >= 0 and < 2**63 such as 0-9 or 0,3,5-7") from None
    if not ranges:
        raise UsageError("--seeds is empty; give seeds such as 0-9")
    if sum(high - low + 1 for low, high in ranges) > MAX_RUNS:
        raise UsageError(f"--seeds {text!r}: more than {MAX_RUNS:,} seeds; a sweep has at most {MAX_RUNS:,} runs")
    seeds: dict[int, None] = {}
    for low, high in ranges:
        seeds.update(dict.fromkeys(range(low, high + 1)))
    return tuple(seeds)


def check_run_count(seeds, grid) -> int:
    """The number of runs (grid combinations x seeds); UsageError past :data:`MAX_RUNS`, before any is built."""
    count = len(seeds)
    for _, values in grid:
        count *= len(values)
    if count > MAX_RUNS:
        sizes = " x ".join([str(len(values)) for _, values in grid] + [f"{len(seeds)} seed(s)"])
        raise UsageError(f"the sweep would have {count:,} runs ({sizes}); at most {MAX_RUNS:,} are allowed: give "
                         f"fewer seeds or grid values")
    return count


def grid_keys() -> dict[str, str]:
    """Every spelling ``--grid`` accepts -> the config field: the field's name and its flags' spellings (those
    that take a value or set the field True)."""
    keys = {}
    for name in field_names():
        keys[name] = name
        for flag in flag_spellings(name)[0]:
            keys[flag[2:]] = name
    return keys


def grid_texts(name: str, values: str) -> list[tuple[str, str]]:
    """(folder text, flag text) of each value of a ``--grid`` item: values are separated by commas, or, for a
    list field, by ``;`` (a value ``64,64`` is the list, as ``--hidden 64,64``). The older spelling of layer
    sizes, ``64x64`` with commas between values (``32,64x64``), still reads as it did."""
    if _is_list(name):
        if LIST_VALUES not in values and "x" in values:  # the older spelling
            return [(text, text.replace("x", ",")) for text in (v.strip() for v in values.split(",")) if text]
        return [(text, text) for text in (v.strip() for v in values.split(LIST_VALUES)) if text]
    return [(text, text) for text in (v.strip() for v in values.split(",")) if text]


def _is_list(name: str) -> bool:
    return config_field(name).type.startswith("tuple")


def parse_grid(items: list[str]) -> list[tuple[str, list[tuple[str, object]]]]:
    """``["lr=0.01,0.02"]`` -> ``[("lr", [("0.01", 0.01), ("0.02", 0.02)])]``: field, then (text, value) pairs.

    Each value is read by the parser of the field's flag (:func:`experiments.cli.arguments.parse_field_value`); the
    values of a list field are separated by ``;`` (``hidden_sizes=32;64,64``).
    """

    keys = grid_keys()
    grid: list[tuple[str, list[tuple[str, object]]]] = []
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip().lstrip("-")
        name = keys.get(key, keys.get(key.replace("-", "_"), key))
        if not sep or not key:
            raise UsageError(f"--grid {item!r}: expected key=value1,value2 such as lr=0.01,0.02")
        if name in NOT_IN_GRID:
            raise UsageError(f"--grid {item!r}: {name} cannot be swept"
                             + ("; give the seeds with --seeds" if name == "seed" else ""))
        if name not in keys.values():
            known = ", ".join(sorted(set(keys.values()) - set(NOT_IN_GRID)))
            raise UsageError(f"--grid {item!r}: unknown config field {key!r}; known: {known}")
        if name in (g[0] for g in grid):
            raise UsageError(f"--grid {item!r}: {name} is given twice; list all its values in one --grid")
        parsed = []
        for text, flag_text in grid_texts(name, values):
            if "/" in text or "\\" in text:
                raise UsageError(f"--grid {item!r}: values become folder names and cannot contain '/'")
            try:
                parsed.append((text, parse_field_value(name, flag_text)))
            except argparse.ArgumentTypeError as exc:
                hint = f"; separate the values of a list by ';', its elements by ',' ({name}='32;64,64')" \
                    if _is_list(name) else ""
                raise UsageError(f"--grid {item!r}: bad value {text!r} for {name} ({exc}){hint}") from None
        if not parsed:
            raise UsageError(f"--grid {item!r}: no values; give them as {key}=value1,value2")
        unique: list[tuple[str, object]] = []
        for text, value in parsed:  # a value given twice (0.01,0.01 or 0.01,0.010) is one run, as seeds are
            if all(value != kept for _, kept in unique):
                unique.append((text, value))
        grid.append((name, unique))
    return grid


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a sweep; plain data, so it crosses process (and machine) boundaries."""

    root: str
    """Absolute path of the sweep folder (on the machine that runs the sweep)."""
    variant: str
    seed: int
    config: dict
    hparams: dict
    command: str = ""
    """The sweep's command line, recorded in the run's ``run.json``."""

    @property
    def key(self) -> str:
        return f"{self.variant}/seed-{self.seed}"

    @property
    def run_dir(self) -> str:
        return os.path.join(self.root, self.variant, f"seed-{self.seed}")


def variant_name(keys, texts) -> str:
    """The variant folder of one combination of grid values: ``lr=0.01,gamma=0.99`` (``base`` without a grid)."""
    return ",".join(f"{key}={text}" for key, text in zip(keys, texts)) or NO_GRID_VARIANT


def run_keys(grid, seeds) -> list[str]:
    """The ``<variant>/seed-<s>`` of every run of the grid (as :func:`parse_grid` gives it) and seeds, in
    :func:`expand`'s order: what a sweep folder holds, without building a config."""
    keys = [key for key, _ in grid]
    return [f"{variant_name(keys, [text for text, _ in combo])}/seed-{seed}"
            for combo in itertools.product(*(values for _, values in grid)) for seed in seeds]


def expand(base: Config, grid, seeds, root: str, name: str, command: str = "") -> list[RunSpec]:
    """Preset x grid x seeds, every config validated (ConfigError names the first bad one)."""
    specs = []
    keys = [key for key, _ in grid]
    for combo in itertools.product(*(values for _, values in grid)):
        variant = variant_name(keys, [text for text, _ in combo])
        changes = {key: value for key, (_, value) in zip(keys, combo)}
        for seed in seeds:
            config = base.replace(name=name, seed=seed, **changes)
            hparams = {k: v for k, v in config_hparams(config).items() if k != "name"}
            specs.append(RunSpec(root=root, variant=variant, seed=seed, config=config.to_dict(),
                                 hparams={"variant": variant, **hparams}, command=command))
    return specs
