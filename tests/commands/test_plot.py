"""``python -m experiments.plot`` on hand-made progress.csv files: the band, the interpolation, the table, the PNG."""
import csv
import math
import struct

import numpy as np
import pytest

from blocs.metrics import PROGRESS_COLUMNS
from experiments.curves.confidence import mean_and_ci, t_quantile
from experiments.curves.discovery import find_runs, group
from experiments.curves.statistics import common_grid, curves, first_epoch_reaching, interpolate
from tests.helpers import run_cli, run_module

T2 = 4.302652729911275  # t(0.975) with 2 degrees of freedom
T1 = 12.706204736174707  # ... with 1


def write_run(folder, returns, steps_per_epoch, seed, solved=...):
    """A run's files by hand; ``solved``: its ``solved_env_steps`` once solved (None: never), or ``...`` for a
    run written before Gym's criterion was recorded (no such column)."""
    folder.mkdir(parents=True)
    columns = [c for c in PROGRESS_COLUMNS if solved is not ... or c not in ("return_last100", "solved_env_steps")]
    with open(folder / "progress.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        for epoch, ret in enumerate(returns):
            row = dict.fromkeys(PROGRESS_COLUMNS, 0)
            row.update(epoch=epoch, env_steps=steps_per_epoch * (epoch + 1), return_mean=ret,
                       solved_env_steps="nan" if solved in (None, ...) else solved)
            writer.writerow(row)
    (folder / "config.json").write_text(f'{{"seed": {seed}, "env_id": "CartPole-v0"}}')


@pytest.fixture
def hand_made(tmp_path):
    """Variant A: 3 seeds, 6 epochs, 100 steps each; variant B: 2 seeds of 5 and 7 epochs, 1000 steps each."""
    root = tmp_path / "sweep"
    for seed, base in enumerate((0, 10, 20)):
        write_run(root / "A" / f"seed-{seed}", [base + 10 * e for e in range(6)], 100, seed)
    write_run(root / "B" / "seed-0", [100.0] * 5, 1000, 0)
    write_run(root / "B" / "seed-1", [200.0] * 7, 1000, 1)
    (root / "B" / "seed-9").mkdir()  # a failed run: no progress.csv, left out
    return root


def test_t_quantiles_match_the_tables():
    assert t_quantile(1) == pytest.approx(T1, abs=1e-6)
    assert t_quantile(2) == pytest.approx(T2, abs=1e-6)
    assert t_quantile(9) == pytest.approx(2.262157, abs=1e-5)
    assert t_quantile(29) == pytest.approx(2.045230, abs=1e-5)
    assert t_quantile(1000) == pytest.approx(1.962339, abs=1e-4)


def test_mean_and_ci_by_hand():
    mean, half, count = mean_and_ci(np.array([[0.0, 5.0], [10.0, np.nan], [20.0, np.nan]]))
    assert mean.tolist() == [10.0, 5.0] and count.tolist() == [3, 1]
    assert half[0] == pytest.approx(T2 * 10.0 / math.sqrt(3))  # s = 10 over 3 seeds
    assert math.isnan(half[1])  # one seed: no band


def test_interpolation_onto_a_common_grid_never_extrapolates():
    out = interpolate(np.array([0.0, 100.0, 200.0]), np.array([0.0, 10.0, 20.0]), np.array([0, 50, 150, 250.0]))
    assert out[:3].tolist() == [0.0, 5.0, 15.0] and math.isnan(out[3])


def test_bands_on_hand_made_runs(hand_made):
    runs, empty = find_runs(str(hand_made))
    assert empty == []
    variants = group(runs)
    assert sorted(variants) == ["A", "B"] and [r.seed for r in variants["A"]] == [0, 1, 2]
    grid = common_grid(runs, "epoch")
    assert grid.tolist() == list(range(7))
    mean, half, count = mean_and_ci(curves(variants["A"], "return_mean", "epoch", grid))
    assert mean[:6].tolist() == [10.0 + 10 * e for e in range(6)]
    assert half[:6] == pytest.approx([T2 * 10 / math.sqrt(3)] * 6)
    assert count.tolist() == [3] * 6 + [0]
    mean, half, count = mean_and_ci(curves(variants["B"], "return_mean", "epoch", grid))
    assert mean.tolist() == [150.0] * 5 + [200.0] * 2 and count.tolist() == [2] * 5 + [1] * 2
    assert half[0] == pytest.approx(T1 * math.sqrt(5000) / math.sqrt(2))  # s of (100, 200) is sqrt(5000)
    # On env steps the runs of A (100 steps an epoch) and B (1000) share one grid of 200 points.
    grid = common_grid(runs, "env_steps")
    assert (grid[0], grid[-1], len(grid)) == (100.0, 7000.0, 200)
    a = curves(variants["A"], "return_mean", "env_steps", grid)
    assert np.isfinite(a[:, grid <= 600]).all() and np.isnan(a[:, grid > 600]).all()
    assert a[0, 1] == pytest.approx((grid[1] - 100) / 100 * 10)  # linear between epochs 0 and 1 of seed 0


def test_first_epoch_reaching_by_hand():
    assert first_epoch_reaching([0, 10, 20, 30, 40, 50], 30) == 5
    assert first_epoch_reaching([10, 20, 30, 40, 50, 60], 30) == 4
    assert first_epoch_reaching([140, 0, 0, 0, 0], 30) is None  # one lucky epoch: average 28
    assert first_epoch_reaching([100] * 4, 30) is None  # shorter than the window


def png_size(path):
    data = path.read_bytes()[:24]
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_plot_command_writes_the_png_and_the_tables(hand_made, tmp_path):
    out = tmp_path / "figs" / "curves.png"
    result = run_cli("experiments.plot", str(hand_made), "--x", "epoch", "--goal", "30", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert png_size(out) == (800, 500)
    with open(tmp_path / "figs" / "curves.csv", newline="") as f:
        rows = {row["variant"]: row for row in csv.DictReader(f)}
    assert list(rows) == ["A", "B"]
    a, b = rows["A"], rows["B"]
    # A: last-5 averages 30, 40, 50; the 5-epoch average reaches 30 at epochs 5, 4, 4 (env steps 600, 500, 500).
    assert (a["seeds"], float(a["final_mean"]), a["reached"]) == ("3", 40.0, "3")
    assert float(a["final_ci95"]) == pytest.approx(T2 * 10 / math.sqrt(3))
    assert (float(a["epochs_to_goal"]), float(a["env_steps_to_goal"])) == (4.0, 500.0)
    # B: last-5 averages 100 and 200; both reach 30 at epoch 4 (5000 steps).
    assert (b["seeds"], float(b["final_mean"]), float(b["epochs_to_goal"]), float(b["env_steps_to_goal"])) == \
        ("2", 150.0, 4.0, 5000.0)
    assert float(b["final_ci95"]) == pytest.approx(T1 * math.sqrt(5000) / math.sqrt(2))
    table = (tmp_path / "figs" / "curves.md").read_text().splitlines()
    assert [line.split("|")[1].strip() for line in table[2:]] == ["A", "B"]
    assert "| A | 3 | 40.0 ± 24.8 | 4 | 500 | 3/3 |" in table
    assert "\n".join(table) in result.stdout


def test_goal_defaults_to_the_envs_threshold_and_medians_count_misses(hand_made, tmp_path):
    result = run_cli("experiments.plot", str(hand_made), "--out", str(tmp_path / "p.png"))
    assert result.returncode == 0, result.stderr
    with open(tmp_path / "p.csv", newline="") as f:
        rows = {row["variant"]: row for row in csv.DictReader(f)}
    assert rows["A"]["goal"] == "195.0"  # CartPole-v0's reward threshold
    assert (rows["A"]["reached"], rows["A"]["epochs_to_goal"]) == ("0", "inf")
    assert (rows["B"]["reached"], float(rows["B"]["epochs_to_goal"])) == ("1", math.inf)  # half missed
    assert "not reached" in (tmp_path / "p.md").read_text()


@pytest.mark.parametrize("args, message", [
    (("--metric", "nope"), "--metric 'nope' is not a numeric column"),
    (("--out", "x.jpg"), "give a file name ending in .png"),
    (("--window", "0"), "invalid --window 0"),
])
def test_bad_input_is_one_line_exit_2(hand_made, args, message):
    result = run_cli("experiments.plot", str(hand_made), *args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr


def test_a_folder_without_runs_is_a_usage_error(tmp_path):
    result = run_module("experiments.plot", str(tmp_path))
    assert result.returncode == 2 and "no run with a non-empty progress.csv" in result.stderr
    result = run_module("experiments.plot", str(tmp_path / "missing"))
    assert result.returncode == 2 and "is not a folder" in result.stderr


def test_repeated_seeds_are_refused_not_counted(tmp_path):
    """Two runs of one seed are one seed's numbers twice: counting them would draw a band of zero width."""
    root = tmp_path / "essay-cartpole"
    write_run(root / "20261212-070000-seed0", [20.0, 40.0], 100, 0)
    write_run(root / "20261212-080000-seed0", [20.0, 40.0], 100, 0)
    write_run(root / "20261212-090000-seed1", [25.0, 45.0], 100, 1)
    before = sorted(p.name for p in root.iterdir())
    result = run_cli("experiments.plot", str(root))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "2 runs have seed 0" in lines[0] and "20261212-080000-seed0" in lines[0], lines
    assert sorted(p.name for p in root.iterdir()) == before  # nothing written


def test_help_prints_percent_signs_once():
    from experiments.plot import build_parser

    text = build_parser().format_help()
    assert "95% confidence band" in text and "%%" not in text


def test_the_env_steps_to_solve_per_variant_are_tabled_and_drawn(tmp_path):
    """Runs that record Gym's criterion: the median and the largest env steps to solve over seeds, a seed that
    never solved counting as later than any that did; and a picture of each seed's."""
    root = tmp_path / "sweep"
    for seed, solved in enumerate((21_000, 25_000, None)):
        write_run(root / "fast" / f"seed-{seed}", [10, 20, 200, 200, 200, 200], 10_000, seed, solved)
    for seed, solved in enumerate((30_000, 34_000)):
        write_run(root / "slow" / f"seed-{seed}", [10, 20, 30, 200, 200, 200], 10_000, seed, solved)
    out = tmp_path / "p.png"
    result = run_cli("experiments.plot", str(root), "--out", str(out))
    assert result.returncode == 0, result.stderr
    table = (tmp_path / "p.md").read_text().splitlines()
    assert table[2].endswith("| 25,000 / not solved | 2/3 |") and table[3].endswith("| 32,000 / 34,000 | 2/2 |")
    with open(tmp_path / "p.csv", newline="") as f:
        rows = {row["variant"]: row for row in csv.DictReader(f)}
    assert (float(rows["slow"]["solved_median"]), float(rows["slow"]["solved_max"])) == (32000.0, 34000.0)
    width, height = png_size(tmp_path / "p-solve.png")
    assert width == 800 and height > 100


def test_runs_written_before_the_criterion_was_recorded_get_no_solve_columns(hand_made, tmp_path):
    result = run_cli("experiments.plot", str(hand_made), "--out", str(tmp_path / "p.png"))
    assert result.returncode == 0, result.stderr
    assert "solve" not in (tmp_path / "p.md").read_text() and not (tmp_path / "p-solve.png").exists()
