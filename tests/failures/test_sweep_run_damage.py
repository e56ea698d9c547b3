"""One rule for a sweep run's own damaged files on ``sweep --resume``: the run whose ``last.json`` (or
``run.json``) cannot be used fails alone, in its own job, with a line that names the file and no flag the sweep
lacks; the other runs are kept or continue. Only a ``sweep.json`` that differs from every way the runs were made
refuses the whole sweep (tests/commands/test_sweep_edits.py)."""
import json
import shutil

import pytest

from tests.helpers import run_cli

RUNS = ["lr=0.01/seed-0", "lr=0.01/seed-1", "lr=0.02/seed-0", "lr=0.02/seed-1"]


def copied(local_sweep, tmp_path):
    root = tmp_path / "grid"
    shutil.copytree(local_sweep[0], root)
    return root


def made_partial(run):
    """``run`` (2 epochs, finished) made one whose last checkpoint is its first epoch's, so --resume continues it."""
    path = run / "checkpoints" / "last.json"
    index = json.loads(path.read_text())
    rows = (run / "progress.csv").read_text().splitlines()
    header, row = rows[0].split(","), rows[1].split(",")
    index.update(checkpoint="last-1", epochs_done=1, env_steps=int(row[header.index("env_steps")]),
                 kept=["last-1"])
    path.write_text(json.dumps(index))
    return index


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["unreadable", "another config", "run.json"])
def test_a_damaged_run_file_fails_only_its_run(local_sweep, tmp_path, damage):
    root = copied(local_sweep, tmp_path)
    run = root / RUNS[0]
    index = made_partial(run)
    path = run / ("run.json" if damage == "run.json" else "checkpoints/last.json")
    if damage == "another config":  # what the checkpoint says it was trained with is not what config.json says
        path.write_text(json.dumps({**index, "config": {**index["config"], "gamma": 0.5}}))
    else:
        path.write_text("{not json")
    result = run_cli("experiments.sweep", "--resume", str(root), "--workers", "1")
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stdout + result.stderr
    assert "3 finished run(s) kept, 1 continue from their last checkpoint, 0 start" in result.stdout
    (line,) = [ln for ln in result.stderr.splitlines() if ln.startswith("FAILED ")]
    assert line.startswith(f"FAILED {RUNS[0]}: "), line
    assert "sweep.json" not in result.stderr and "--checkpoint" not in result.stderr, result.stderr
    if damage == "another config":
        assert "gamma is 1.0 there but the checkpoint was trained with 0.5" in line, line
    else:
        assert f"{path}" in line and path.read_text() == "{not json", line  # named, and left as it is
