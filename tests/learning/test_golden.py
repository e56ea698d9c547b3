"""Golden numbers: short runs of the presets, pinned.

The graph's initialisers draw their seeds from the order in which ops are created (``set_random_seed``), so
a refactor that moves a line can change every number silently. ``golden_rows.json`` holds the progress rows
(without the wall-clock columns) of these runs as the code produced them; a change that alters one number
fails here with the first epoch and column that differ. If a number must change on purpose, regenerate the
file (``python -m tests.learning.test_golden``) and say why in the commit.

What is exact, and where (:func:`row_differences`):

- The columns that count the sampled trajectories (``env_steps``, ``trajectories``, the returns, the lengths,
  the step counts) are compared bit for bit on every machine. They are sums of rewards and steps of the
  episodes the policy played; a last-bit difference in the policy's probabilities could in principle flip one
  sampled action, but over these rows it never does (measured: identical on AVX2 and AVX-512 machines).
- The float diagnostics the graph and the baselines compute by float32 reductions (:data:`FLOAT_DIAGNOSTICS`:
  loss, entropy, gradient norm, baseline value, explained variance, value loss) are compared to a relative
  tolerance of :data:`RELATIVE_TOLERANCE`. TensorFlow's CPU kernels split their sums by the CPU's vector
  width, so these differ in the last bits between an AVX2 and an AVX-512 machine. Measured over all golden
  rows: up to 3e-6 relative for the gradient norm, entropy and loss by epoch 49, up to 4.3e-6 for the
  explained variance and baseline values (an AMD EPYC with AVX2 against an Intel Xeon with AVX-512); and on
  one AVX-512 machine with oneDNN capped to narrower instruction sets (``ONEDNN_MAX_CPU_ISA``): at most
  2.5e-6 (AVX2), 2.7e-6 (AVX) and 3.3e-6 (SSE4.1), all in the gradient norm. 1e-5 is 2.3 times the largest
  of these (about 84 float32 ulps), and thousands of times smaller than what a moved initialiser does: on
  the same first batch, the gradient norm moves by 7e-2 relative, and from the second epoch on the
  trajectories differ (:func:`test_a_moved_initialiser_fails_the_guard`).

On one machine everything is exact: a rerun, a resume and a sweep's run give the same bits (those tests
compare runs made on the same machine, bit for bit).

The runs are made in a fresh process, as ``make train`` makes its run: TensorFlow sizes one CPU thread pool
for the whole process from the first session's options, so in a process that has already made other sessions
(a test worker) a matmul may split its sums differently and change the last bits.
"""
import json
import math
import os
import pathlib
import sys

import pytest

from blocs.metrics import BASELINE_METRICS, GRAPH_METRICS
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
FLOAT_DIAGNOSTICS = frozenset(m.key for m in GRAPH_METRICS + BASELINE_METRICS)
"""Columns computed by float32 reductions in TensorFlow's kernels: equal to :data:`RELATIVE_TOLERANCE` across
machines. Every other column is exact."""
RELATIVE_TOLERANCE = 1e-5
"""2.3 times the largest cross-CPU difference measured over the golden rows (the module's docstring)."""


def preset_rows(name: str, epochs: int | None) -> list[dict]:
    """The progress rows of a preset trained in-process, wall-clock columns dropped."""
    from experiments.presets import PRESETS
    from experiments.runs import build_trainer, train_rows

    config = PRESETS[name] if epochs is None else PRESETS[name].replace(epochs=epochs)
    return [{k: v for k, v in row.items() if k not in WALL_CLOCK} for row in train_rows(build_trainer(config))]


def all_rows() -> dict:
    return {name: preset_rows(name, epochs) for name, epochs in CASES.items()}


def row_differences(want: dict, got: dict) -> list[str]:
    """What the guard refuses in one progress row: ``'column got != want'`` for every column that differs, bit
    for bit where it is exact, by more than :data:`RELATIVE_TOLERANCE` where it is a float diagnostic."""
    if set(got) != set(want):
        return [f"columns {sorted(got)} != {sorted(want)}"]
    return [f"{k} {got[k]!r} != {want[k]!r}" for k in want
            if not (math.isclose(got[k], want[k], rel_tol=RELATIVE_TOLERANCE) if k in FLOAT_DIAGNOSTICS
                    else got[k] == want[k] or both_nan(got[k], want[k]))]


def both_nan(a, b) -> bool:
    """NaN is what a column holds until it has a value (``solved_env_steps`` before the run is solved)."""
    return isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)


def assert_rows_match(expected: list[dict], got: list[dict]) -> None:
    assert len(got) == len(expected)
    for want, row in zip(expected, got):
        diff = row_differences(want, row)
        assert not diff, f"epoch {want['epoch']}: {', '.join(diff)}"


def golden(name: str) -> list[dict]:
    return json.loads(GOLDEN.read_text())[name]


def fresh_process_rows(tmp_path_factory, name: str, env=None) -> dict:
    """:func:`all_rows` from a new process (with ``env``), made once per test run."""
    def make(folder):
        result = run_module("tests.learning.test_golden", "--print", timeout=600, env=env)
        assert result.returncode == 0, result.stderr
        return json.loads(result.stdout)

    return made_once(tmp_path_factory, name, make)[1]


@pytest.fixture(scope="module")
def fresh_rows(tmp_path_factory):
    return fresh_process_rows(tmp_path_factory, "golden-rows")


@pytest.mark.parametrize("name", CASES)
def test_preset_rows_match_the_golden_file(name, fresh_rows):
    assert_rows_match(golden(name), fresh_rows[name])


@pytest.mark.slow
def test_the_guard_passes_with_the_reductions_of_a_narrower_cpu(tmp_path_factory):
    """oneDNN capped to AVX2 on this machine sums as an AVX2 machine would: the last bits of the float
    diagnostics move (where the CPU has wider vectors), and the guard still passes."""
    env = {**os.environ, "ONEDNN_MAX_CPU_ISA": "AVX2"}
    rows = fresh_process_rows(tmp_path_factory, "golden-rows-avx2", env)
    for name in CASES:
        assert_rows_match(golden(name), rows[name])


def test_the_guard_is_exact_on_trajectory_columns_and_tight_on_float_diagnostics():
    want = golden("cartpole-rtg-value")[2]
    assert row_differences(want, dict(want)) == []
    for key in FLOAT_DIAGNOSTICS & set(want):
        assert row_differences(want, {**want, key: want[key] * (1 + 4.3e-6)}) == [], key
        assert len(row_differences(want, {**want, key: want[key] * (1 + 2e-5)})) == 1, key
    for key in set(want) - FLOAT_DIAGNOSTICS:
        if both_nan(want[key], want[key]):  # no value yet: any number is a difference
            assert row_differences(want, {**want, key: 0.0}) == [f"{key} 0.0 != nan"], key
            continue
        nudged = want[key] + 1 if isinstance(want[key], int) else math.nextafter(want[key], math.inf)
        assert row_differences(want, {**want, key: nudged}) == [f"{key} {nudged!r} != {want[key]!r}"], key
    assert row_differences(want, {k: v for k, v in want.items() if k != "loss"})  # a column lost


def test_a_moved_initialiser_fails_the_guard(monkeypatch):
    """One op created before the policy (as a refactor that moves a line would) shifts the seeds of every
    initialiser after it. The first batch is sampled by a near-uniform policy either way, so only the float
    diagnostics can tell: the loss is 5 tolerances off, the gradient norm over a thousand; from the second epoch the
    trajectories differ too. The same run without the op passes."""
    import agents.graph as graph
    from blocs.tf1 import tf

    epochs = 2
    assert_rows_match(golden("essay-cartpole")[:epochs], preset_rows("essay-cartpole", epochs))

    policy = graph._policy

    def moved(*args, **kwargs):
        tf.compat.v1.random_uniform([1], name="moved")
        return policy(*args, **kwargs)

    monkeypatch.setattr(graph, "_policy", moved)
    (first, second), got = golden("essay-cartpole")[:epochs], preset_rows("essay-cartpole", epochs)
    assert row_differences(first, {**got[0], "grad_norm": first["grad_norm"], "loss": first["loss"]}) == []
    assert abs(got[0]["grad_norm"] - first["grad_norm"]) > 1000 * RELATIVE_TOLERANCE * first["grad_norm"]
    assert {"env_steps", "trajectories", "return_mean"} <= {d.split()[0] for d in row_differences(second, got[1])}


def test_make_train_numbers():
    """The numbers README quotes for ``make train`` (essay-cartpole, seed 0, 50 epochs)."""
    last = golden("essay-cartpole")[-1]
    assert (last["epoch"], last["env_steps"], last["loss"]) == (49, 287825, 54.20352554321289)


if __name__ == "__main__":  # regenerate the golden file; with --print, write the rows to stdout instead
    text = json.dumps(all_rows(), indent=1) + "\n"
    if sys.argv[1:] == ["--print"]:
        sys.stdout.write(text)
    else:
        GOLDEN.write_text(text)
        print(f"wrote {GOLDEN}", file=sys.stderr)
