"""Golden numbers: short runs of the presets pinned to the last bit.

The graph's initialisers draw their seeds from the order in which ops are created (``set_random_seed``), so
a refactor that moves a line can change every number silently. ``golden_rows.json`` holds the progress rows
(without the wall-clock columns) of these runs as the code produced them; a change that alters one number
fails here with the first epoch and column that differ. If a number must change on purpose, regenerate the
file (``python -m tests.test_golden``) and say why in the commit.

The runs are made in a fresh process, as ``make train`` makes its run: TensorFlow sizes one CPU thread pool
for the whole process from the first session's options, so in a process that has already made other sessions
(a test worker) a matmul may split its sums differently and change the last bits.
"""
import json
import pathlib
import sys

import pytest

from tests.helpers import made_once, run_module

GOLDEN = pathlib.Path(__file__).with_name("golden_rows.json")
CASES = {  # preset -> epochs (None: the preset's own)
    "essay-cartpole": None,
    "cartpole-full-optimal": 3,
    "cartpole-rtg-value": 3,
    "cartpole-rtg-mean": 3,
    "inverted-pendulum": 2,
}
WALL_CLOCK = {"seconds", "time_sampling", "time_weights", "time_update"}


def preset_rows(name: str, epochs: int | None) -> list[dict]:
    """The progress rows of a preset trained in-process, wall-clock columns dropped."""
    from experiments.configs import PRESETS
    from experiments.runs import build_trainer, train_rows

    config = PRESETS[name] if epochs is None else PRESETS[name].replace(epochs=epochs)
    return [{k: v for k, v in row.items() if k not in WALL_CLOCK} for row in train_rows(build_trainer(config))]


def all_rows() -> dict:
    return {name: preset_rows(name, epochs) for name, epochs in CASES.items()}


@pytest.fixture(scope="module")
def fresh_rows(tmp_path_factory):
    """:func:`all_rows` from a new process, made once per test run."""
    def make(folder):
        result = run_module("tests.test_golden", "--print", timeout=600)
        assert result.returncode == 0, result.stderr
        return json.loads(result.stdout)

    return made_once(tmp_path_factory, "golden-rows", make)[1]


@pytest.mark.parametrize("name", CASES)
def test_preset_rows_are_bit_identical(name, fresh_rows):
    expected = json.loads(GOLDEN.read_text())[name]
    got = fresh_rows[name]
    assert len(got) == len(expected)
    for want, row in zip(expected, got):
        assert set(row) == set(want), f"epoch {want['epoch']}: columns changed"
        diff = [k for k in want if row[k] != want[k]]
        assert not diff, f"epoch {want['epoch']}: {', '.join(f'{k} {row[k]!r} != {want[k]!r}' for k in diff)}"


def test_make_train_numbers():
    """The numbers README quotes for ``make train`` (essay-cartpole, seed 0, 50 epochs)."""
    last = json.loads(GOLDEN.read_text())["essay-cartpole"][-1]
    assert (last["epoch"], last["env_steps"], last["loss"]) == (49, 287825, 54.20352554321289)


if __name__ == "__main__":  # regenerate the golden file; with --print, write the rows to stdout instead
    text = json.dumps(all_rows(), indent=1) + "\n"
    if sys.argv[1:] == ["--print"]:
        sys.stdout.write(text)
    else:
        GOLDEN.write_text(text)
        print(f"wrote {GOLDEN}", file=sys.stderr)
