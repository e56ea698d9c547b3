"""``python -m experiments.sweep`` as a user runs it: a local grid x seeds, a failing run, Ctrl-C, HParams. The
Ray backend (the same layout and numbers as the local one) is tested in test_sweep_cluster.py."""
import csv
import glob
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from blocs.config import Config
from blocs.errors import UsageError
from experiments.runs import CONFIG_FILE, PROGRESS_FILE
from experiments.sweep_lab.grid import parse_grid, parse_seeds
from tests.helpers import ROOT, assert_complete_run, assert_usage_error, run_cli, snapshot

SMALL = ("--epochs", "2", "--batch-size", "200", "--num-envs", "4")
TIMING_COLUMNS = {"seconds", "time_sampling", "time_weights", "time_update"}


def progress(run_dir):
    with open(os.path.join(run_dir, PROGRESS_FILE), newline="") as f:
        return list(csv.DictReader(f))


def without_timing(rows):
    return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in rows]


# --- parsing -------------------------------------------------------------------------------------------------
def test_seeds_by_hand():
    assert parse_seeds("0-3") == (0, 1, 2, 3)
    assert parse_seeds("5,0-2,1") == (5, 0, 1, 2)
    for bad in ("3-1", "x", "-1", ""):
        with pytest.raises(UsageError):
            parse_seeds(bad)


def test_grid_values_take_the_field_types():
    grid = parse_grid(["lr=0.01,0.02", "hidden=32,64x64", "reward_to_go=false,1", "--batch-size=100"])
    assert grid == [("lr", [("0.01", 0.01), ("0.02", 0.02)]),
                    ("hidden_sizes", [("32", (32,)), ("64x64", (64, 64))]),
                    ("reward_to_go", [("false", False), ("1", True)]),
                    ("batch_size", [("100", 100)])]
    for bad, message in ((["seed=1,2"], "--seeds"), (["nope=1"], "unknown config field"),
                         (["full-return=true"], "unknown config field"), (["lr=fast"], "bad value"),
                         (["lr"], "expected key=value"), (["lr=1", "lr=2"], "given twice"),
                         (["env=a/b"], "cannot contain '/'"), (["reward_to_go=maybe"], "expected true or false")):
        with pytest.raises(UsageError, match=message):
            parse_grid(bad)


# --- a local sweep (the local_sweep fixture of conftest.py) ------------------------------------------------
def test_local_sweep_writes_one_complete_run_folder_per_run(local_sweep):
    root, result = local_sweep
    assert result.returncode == 0, result.stdout + result.stderr
    assert sorted(os.listdir(root)) == ["lr=0.01", "lr=0.02", "sweep.json"]
    for lr in ("0.01", "0.02"):
        assert sorted(os.listdir(root / f"lr={lr}")) == ["seed-0", "seed-1"]
        for seed in (0, 1):
            run_dir = root / f"lr={lr}" / f"seed-{seed}"
            assert_complete_run(run_dir, epochs=2)
            config = Config.from_json((run_dir / CONFIG_FILE).read_text())
            assert (config.lr, config.seed, config.epochs, config.batch_size, config.name) == \
                (float(lr), seed, 2, 200, "grid")
    sweep = json.loads((root / "sweep.json").read_text())
    assert sweep["variants"] == ["lr=0.01", "lr=0.02"] and sweep["seeds"] == [0, 1]
    out = result.stdout
    assert out.count("] done ") == 4 and "[4/4]" in out  # one line per run as it ends
    assert "sweep finished: 4 done, 0 running, 0 failed of 4" in out
    assert "Traceback" not in result.stderr


def test_a_sweep_run_is_the_same_as_a_training_run(local_sweep, tmp_path):
    root, _ = local_sweep
    result = run_cli("experiments.train", *SMALL, "--seed", "1", "--lr", "0.02", "--logdir", str(tmp_path),
                        "--run-name", "r")
    assert result.returncode == 0, result.stderr
    assert without_timing(progress(tmp_path / "essay-cartpole" / "r")) == \
        without_timing(progress(root / "lr=0.02" / "seed-1"))


@pytest.mark.slow  # three training processes beside the sweep
def test_three_runs_on_one_worker_are_bit_identical_to_three_train_commands(tmp_path):
    """One worker trains the three runs one after another in one process (each in its own graph and
    session); each run still has every number of ``python -m experiments.train`` of its config and seed, run
    in a process of its own, to the last bit (one machine)."""
    from tests.helpers import run_module

    epochs = ("--epochs", "4")
    result = run_cli("experiments.sweep", "--config", "essay-cartpole", *epochs, "--seeds", "0-2", "--workers",
                     "1", "--logdir", tmp_path, "--name", "one-worker")
    assert result.returncode == 0, result.stdout + result.stderr
    for seed in (0, 1, 2):
        alone = run_module("experiments.train", "--config", "essay-cartpole", *epochs, "--seed", str(seed),
                           "--logdir", str(tmp_path / "alone"), "--run-name", f"seed{seed}")
        assert alone.returncode == 0, alone.stderr
        rows = without_timing(progress(tmp_path / "one-worker" / "base" / f"seed-{seed}"))
        alone = progress(tmp_path / "alone" / "essay-cartpole" / f"seed{seed}")
        assert len(rows) == 4 and rows == without_timing(alone)


def test_the_summary_of_the_sweep_matches_its_runs(local_sweep, tmp_path):
    root, _ = local_sweep
    out = tmp_path / "summary.png"
    result = run_cli("experiments.plot", str(root), "--goal", "1000", "--out", str(out))
    assert result.returncode == 0, result.stderr
    with open(tmp_path / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [row["variant"] for row in rows] == ["lr=0.01", "lr=0.02"]
    for row in rows:
        finals = [sum(float(r["return_mean"]) for r in progress(root / row["variant"] / f"seed-{s}")) / 2
                  for s in (0, 1)]
        assert row["seeds"] == "2" and row["reached"] == "0"
        assert float(row["final_mean"]) == pytest.approx(sum(finals) / 2)
        assert row["epochs_to_goal"] == "inf"


def test_hparams_summaries_are_in_each_run_event_file(local_sweep):
    from tensorboard.plugins.hparams import api_pb2, metadata

    from blocs.tf1 import tf1

    root, _ = local_sweep
    run_dir = root / "lr=0.02" / "seed-1"
    (path,) = glob.glob(str(run_dir / "events.out.tfevents.*"))
    values = {}
    for event in tf1.train.summary_iterator(path):
        for value in event.summary.value:
            values[value.tag] = value
    start = values[metadata.SESSION_START_INFO_TAG]
    assert start.metadata.plugin_data.plugin_name == metadata.PLUGIN_NAME
    info = metadata.parse_session_start_info_plugin_data(start.metadata.plugin_data.content)
    assert info.hparams["lr"].number_value == pytest.approx(0.02)
    assert info.hparams["seed"].number_value == 1
    assert info.hparams["variant"].string_value == "lr=0.02"
    assert info.hparams["hidden_sizes"].string_value == "64"
    assert info.group_name == "lr=0.02/seed-1"  # one row per run in the HParams table
    end = metadata.parse_session_end_info_plugin_data(
        values[metadata.SESSION_END_INFO_TAG].metadata.plugin_data.content)
    assert end.status == api_pb2.STATUS_SUCCESS
    rows = progress(run_dir)
    assert values["summary/return_average"].simple_value == pytest.approx(float(rows[-1]["return_mean"]))
    assert values["summary/return_moving_average"].simple_value == \
        pytest.approx(sum(float(r["return_mean"]) for r in rows) / len(rows))
    assert values["summary/env_steps"].simple_value == float(rows[-1]["env_steps"])


@pytest.mark.slow
def test_a_failing_run_is_reported_and_the_others_complete(tmp_path):
    # Every env is made and reset once before anything is written, so the failure comes during training: rewards
    # whose weights overflow float32.
    result = run_cli("experiments.sweep", *SMALL, "--seeds", "3", "--grid", "env=tests.envs:HugeReward-v0,CartPole-v0",
                        "--logdir", str(tmp_path), "--name", "fails")
    assert result.returncode == 1, result.stdout + result.stderr
    assert_complete_run(tmp_path / "fails" / "env_id=CartPole-v0" / "seed-3", epochs=2)
    failed = tmp_path / "fails" / "env_id=tests.envs:HugeReward-v0" / "seed-3"
    assert "NaN or Inf" in (failed / "console.log").read_text()  # the traceback is kept
    assert "FAILED env_id=tests.envs:HugeReward-v0/seed-3: NumericsError: epoch 0: NaN or Inf" in result.stderr
    assert "1 done, 0 running, 1 failed of 2" in result.stdout


@pytest.mark.slow  # a whole sweep whose worker is killed twice: three worker processes import TensorFlow
def test_a_run_whose_process_is_killed_fails_alone_and_its_worker_is_replaced(tmp_path):
    """On one worker: the killed run's worker is replaced, and the runs after it train there."""
    result = run_cli("experiments.sweep", *SMALL, "--seeds", "0-1", "--workers", "1", "--grid",
                     "env=tests.envs:KillsItsProcess-v0,CartPole-v0", "--logdir", str(tmp_path), "--name", "killed")
    assert result.returncode == 1, result.stdout + result.stderr
    for seed in (0, 1):
        assert_complete_run(tmp_path / "killed" / "env_id=CartPole-v0" / f"seed-{seed}", epochs=2)
        assert (f"FAILED env_id=tests.envs:KillsItsProcess-v0/seed-{seed}: the run's process ended with exit code -9"
                in result.stderr)
        killed = json.loads((tmp_path / "killed" / "env_id=tests.envs:KillsItsProcess-v0" / f"seed-{seed}" /
                             "run.json").read_text())["sessions"][-1]
        assert (killed["status"], killed["reason"]) == ("failed", "the run's process ended with exit code -9")
    assert "2 done, 0 running, 2 failed of 4" in result.stdout


@pytest.mark.parametrize("args, message", [
    (("--grid", "seed=1,2"), "seed cannot be swept; give the seeds with --seeds"),
    (("--grid", "lr=0,0.1"), "invalid lr=0.0: must be > 0"),
    (("--grid", "colour=red"), "unknown config field 'colour'"),
    (("--seeds", "4-2"), "--seeds '4-2'"),
    (("--workers", "0"), "invalid --workers 0"),
    (("--ray-address", "127.0.0.1:1"), "--ray-address needs --backend ray"),
    (("--backend", "slurm"), "invalid choice"),
    (("--config", "nope"), "unknown preset 'nope'"),
])
def test_bad_input_is_one_line_exit_2_nothing_written(tmp_path, args, message):
    logdir = tmp_path / "logs"
    result = run_cli("experiments.sweep", *SMALL, *args, "--logdir", str(logdir))
    assert_usage_error(result, message)
    assert not logdir.exists()


def test_an_existing_sweep_folder_is_never_reused(tmp_path):
    (tmp_path / "taken").mkdir()
    result = run_cli("experiments.sweep", *SMALL, "--logdir", str(tmp_path), "--name", "taken")
    assert result.returncode == 2 and "exists already; choose another --name" in result.stderr
    assert os.listdir(tmp_path / "taken") == []


@pytest.mark.slow
def test_ctrl_c_stops_the_sweep_and_keeps_completed_epochs(tmp_path):
    args = [sys.executable, "-m", "experiments.sweep", "--epochs", "500", "--batch-size", "200", "--num-envs",
            "4", "--seeds", "0-1", "--workers", "1", "--logdir", str(tmp_path), "--name", "stop"]
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        first = tmp_path / "stop" / "base" / "seed-0" / PROGRESS_FILE
        while not (first.exists() and len(first.read_text().splitlines()) >= 3):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no epoch completed in time"
            time.sleep(0.5)
        proc.send_signal(signal.SIGINT)  # to the sweep only: it passes the interrupt on to its runs
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, (out, err)
    assert "interrupted: no new runs" in err and "Traceback" not in err
    run = tmp_path / "stop" / "base" / "seed-0"
    rows = progress(run)
    assert 2 <= len(rows) < 500
    last = json.loads((run / "checkpoints" / "last.json").read_text())
    assert 1 <= last["epochs_done"] <= len(rows)  # Ctrl-C stops at once: the epochs checkpointed are kept
    assert (run / "checkpoints" / (last["checkpoint"] + ".index")).exists()
    assert not (tmp_path / "stop" / "base" / "seed-1").exists()  # never started
    assert "not started (1): base/seed-1" in out
    assert "interrupted (1), completed epochs kept: base/seed-0" in out


def test_a_grid_value_given_twice_is_one_run_as_a_seed_given_twice_is():
    from experiments.sweep_lab.grid import parse_grid

    assert parse_grid(["lr=0.01,0.01,0.010,0.02"]) == [("lr", [("0.01", 0.01), ("0.02", 0.02)])]
    assert parse_grid(["hidden=8;8;16"]) == [("hidden_sizes", [("8", (8,)), ("16", (16,))])]


def hold_lock(folder):
    """Another process holding ``folder``'s lock (as a running sweep driver or training does); kill it after."""
    proc = subprocess.Popen([sys.executable, "-c", "import fcntl, os, sys, time; "
                             "fd = os.open(sys.argv[1], os.O_RDONLY);"
                             " fcntl.flock(fd, fcntl.LOCK_EX); print('locked', flush=True); time.sleep(300)",
                             str(folder)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_a_second_resume_of_a_sweep_is_refused_whole_before_anything_is_written(local_sweep, tmp_path):
    root = tmp_path / "grid"
    shutil.copytree(local_sweep[0], root)
    before = snapshot(root)
    holder = hold_lock(root)
    try:
        result = run_cli("experiments.sweep", "--resume", str(root))
    finally:
        holder.kill()
        holder.wait()
    assert_usage_error(result, f"sweep folder '{root}' is being written by another process (pid {holder.pid}")
    assert snapshot(root) == before


def test_a_sweep_run_refused_by_its_lock_writes_nothing_into_the_run(local_sweep, tmp_path):
    import types

    from experiments.sweep_lab.job import execute

    run = tmp_path / "seed-0"
    shutil.copytree(local_sweep[0] / "lr=0.01" / "seed-0", run)
    before = snapshot(run)
    holder = hold_lock(run)
    try:
        spec = types.SimpleNamespace(key="lr=0.01/seed-0", command="", run_dir=str(run),
                                     config=json.loads((run / "config.json").read_text()))
        result = execute(spec, str(run), resume=True)
    finally:
        holder.kill()
        holder.wait()
    assert result["status"] == "failed" and "is being written by another process" in result["error"]
    assert snapshot(run) == before


def test_the_final_table_lists_every_run_and_marks_none_of_a_healthy_sweep(local_sweep):
    _, result = local_sweep
    lines = result.stdout.splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("run ") and line.endswith("doctor"))
    rows = lines[header + 2:header + 6]
    assert [row.split()[0] for row in rows] == ["lr=0.01/seed-0", "lr=0.01/seed-1", "lr=0.02/seed-0",
                                                "lr=0.02/seed-1"]
    assert all(row.split()[1:3] == ["done", "2"] and row.endswith(" -") for row in rows), rows
    assert "have a doctor's finding" not in result.stdout


def test_the_final_table_marks_a_run_the_doctor_has_a_finding_for(tmp_path):
    import numpy as np

    from experiments.doctor_lab.marks import top_findings
    from experiments.sweep_lab.display import final_table
    from tests.doctor_records import healthy_curve, write_run

    write_run(tmp_path / "base" / "seed-0", *healthy_curve())
    write_run(tmp_path / "base" / "seed-1", np.full(30, 21.0), np.full(30, 0.69), np.full(30, 1.5))
    write_run(tmp_path / "base" / "seed-2", np.full(1, 21.0), np.full(1, 0.69), np.ones(1))  # too short to tell
    keys = [f"base/seed-{s}" for s in range(3)]
    marks = top_findings({key: str(tmp_path / key) for key in keys})
    assert marks == {"base/seed-0": None, "base/seed-1": "learning-rate-too-low", "base/seed-2": None}
    results = [{"key": key, "status": "done", "epochs": 30, "return_moving_average": 21.0} for key in keys]
    rows = final_table(results, marks)[2:]
    assert [row.split()[-1] for row in rows] == ["-", "learning-rate-too-low", "-"]
    assert rows[1].endswith("! learning-rate-too-low")
