"""Stopping and resuming ``python -m experiments.train`` as a user does: real signals to a subprocess. What
follows a stop (the resume, a reference run without one) runs in this process."""
import json
import os
import shlex
import signal
import subprocess
import sys
import time

import pytest

from experiments.runs import CHECKPOINT_DIR, PROGRESS_FILE
from tests.helpers import ROOT, deterministic_rows, run_cli, run_printed

SMALL = ("--batch-size", "200", "--num-envs", "4", "--hidden", "8", "--seed", "5")
ROWS_BEFORE_SIGNAL = 4
WAIT_LIMIT = 240  # seconds: a guard against a hung child, not a timing assertion


def rows_in(path):
    return max(len(path.read_text().splitlines()) - 1, 0) if path.exists() else 0


def start_and_signal(logdir, signum):
    """Start a long run, send ``signum`` once it has logged a few epochs; returns (result, run folder)."""
    run = logdir / "essay-cartpole" / "r"
    proc = subprocess.Popen([sys.executable, "-m", "experiments.train", *SMALL, "--epochs", "100000",
                             "--logdir", str(logdir), "--run-name", "r"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + WAIT_LIMIT
        while rows_in(run / PROGRESS_FILE) < ROWS_BEFORE_SIGNAL:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run logged no epochs"
            time.sleep(0.05)
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=WAIT_LIMIT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), run


def check_stopped_cleanly(result, run, code, name):
    assert result.returncode == code, result.stderr
    assert "Traceback" not in result.stderr
    done = json.loads((run / CHECKPOINT_DIR / "last.json").read_text())["epochs_done"]
    rows = deterministic_rows(run / PROGRESS_FILE)
    # No epoch lost and none half-written: every logged epoch is in the checkpoint, and vice versa.
    assert [int(r["epoch"]) for r in rows] == list(range(done))
    assert done >= ROWS_BEFORE_SIGNAL
    assert f"stopped by {name}: {done} completed epoch(s) are saved in {run}" in result.stderr
    (line,) = [ln for ln in result.stderr.splitlines() if ln.startswith("resume with: ")]
    command = shlex.split(line[len("resume with: "):])
    assert command[1:] == ["-m", "experiments.train", "--resume", str(run)]
    return done, command


@pytest.mark.slow
def test_sigint_then_the_printed_resume_command_gives_the_uninterrupted_numbers(tmp_path):
    result, run = start_and_signal(tmp_path / "a", signal.SIGINT)
    done, command = check_stopped_cleanly(result, run, 130, "SIGINT")
    total = done + 3
    resumed = run_printed(command, "--epochs", str(total))
    assert resumed.returncode == 0, resumed.stderr
    assert f"resumed after epoch {done - 1}, training to {total} epochs" in resumed.stdout
    straight = run_cli("experiments.train", *SMALL, "--epochs", str(total), "--logdir", str(tmp_path / "b"),
                       "--run-name", "r")
    assert straight.returncode == 0, straight.stderr
    assert deterministic_rows(run / PROGRESS_FILE) == \
        deterministic_rows(tmp_path / "b" / "essay-cartpole" / "r" / PROGRESS_FILE)
    # The TensorBoard run continues: a second event file whose steps start where the first stopped.
    from tests.event_files import read_events_steps
    steps = read_events_steps(run, "returns/average")
    assert sorted(steps) == list(range(total))
    assert json.loads((run / "config.json").read_text())["epochs"] == total


@pytest.mark.slow
def test_sigterm_stops_cleanly_with_exit_143(tmp_path):
    result, run = start_and_signal(tmp_path, signal.SIGTERM)
    done, command = check_stopped_cleanly(result, run, 143, "SIGTERM")
    kept = sorted(n for n in os.listdir(run / CHECKPOINT_DIR) if n.startswith("last-") and n.endswith(".index"))
    assert kept[-1] == f"last-{done}.index" and len(kept) <= 2


def test_resume_from_an_older_checkpoint_drops_the_rows_after_it(tmp_path):
    """A crash after some rows but before their checkpoint: resume runs those epochs again, rows not doubled."""
    first = run_cli("experiments.train", *SMALL, "--checkpoint-every", "3", "--logdir", str(tmp_path),
                       "--run-name", "r", "--epochs", "3")
    assert first.returncode == 0, first.stderr
    run = tmp_path / "essay-cartpole" / "r"
    index = run / CHECKPOINT_DIR / "last.json"
    after_three = index.read_text()
    more = run_cli("experiments.train", "--resume", str(run), "--epochs", "5")
    assert more.returncode == 0, more.stderr
    reference = deterministic_rows(run / PROGRESS_FILE)
    assert json.loads(index.read_text())["kept"] == ["last-3", "last-5"]
    # Pretend the process died after epoch 4's row, before its checkpoint, while writing a sixth row.
    index.write_text(after_three)
    with open(run / PROGRESS_FILE, "a") as f:
        f.write("5,123,4,1.0")
    resumed = run_cli("experiments.train", "--resume", str(run), "--epochs", "5")
    assert resumed.returncode == 0, resumed.stderr
    assert "resumed after epoch 2" in resumed.stdout
    assert deterministic_rows(run / PROGRESS_FILE) == reference


def without_column(progress_csv, column):
    """Rewrite a ``progress.csv`` as a version that did not have ``column`` yet would have written it."""
    import csv

    with open(progress_csv, newline="") as f:
        rows = list(csv.reader(f))
    index = rows[0].index(column)
    with open(progress_csv, "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows([row[:index] + row[index + 1:] for row in rows])


def test_a_run_written_before_a_column_was_added_resumes_without_it(tmp_path, monkeypatch):
    from blocs import metrics

    straight = run_cli("experiments.train", *SMALL, "--logdir", str(tmp_path), "--run-name", "straight",
                       "--epochs", "4")
    first = run_cli("experiments.train", *SMALL, "--logdir", str(tmp_path), "--run-name", "old", "--epochs", "2")
    assert straight.returncode == 0 and first.returncode == 0, (straight.stderr, first.stderr)
    run = tmp_path / "essay-cartpole" / "old"
    without_column(run / PROGRESS_FILE, "idle_steps")  # as if idle_steps were the newest column
    header = (run / PROGRESS_FILE).read_text().splitlines()[0]

    refused = run_cli("experiments.train", "--resume", str(run), "--epochs", "4")
    assert refused.returncode == 2 and "not the one this version of experiments.train writes" in refused.stderr
    assert "baseline" not in refused.stderr.split("(")[0]  # a built-in column is no baseline's metric

    monkeypatch.setattr(metrics, "ADDED_COLUMNS", frozenset({"idle_steps"}))
    resumed = run_cli("experiments.train", "--resume", str(run), "--epochs", "4")
    assert resumed.returncode == 0, resumed.stderr
    assert (run / PROGRESS_FILE).read_text().splitlines()[0] == header  # the file goes on with its own columns
    expected = [{k: v for k, v in row.items() if k != "idle_steps"}
                for row in deterministic_rows(tmp_path / "essay-cartpole" / "straight" / PROGRESS_FILE)]
    assert deterministic_rows(run / PROGRESS_FILE) == expected


def test_a_baseline_metric_missing_from_an_old_file_is_still_refused_when_not_added(tmp_path):
    """Only the built-in columns declared added may be missing: a baseline's metric that is gone is not one."""
    first = run_cli("experiments.train", *SMALL, "--baseline", "value", "--logdir", str(tmp_path), "--run-name",
                    "v", "--epochs", "1")
    assert first.returncode == 0, first.stderr
    run = tmp_path / "essay-cartpole" / "v"
    without_column(run / PROGRESS_FILE, "explained_variance")
    refused = run_cli("experiments.train", "--resume", str(run), "--epochs", "2")
    assert refused.returncode == 2 and "explained_variance" in refused.stderr, refused.stderr
