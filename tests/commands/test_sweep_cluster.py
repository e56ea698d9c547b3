"""Sweeps beyond one process: Ctrl-C and --resume (local and Ray: the same layout and numbers as a local sweep
run through), a two-node Ray cluster on loopback with a storage folder apart from the log dir, a node lost
mid-run, and every Ray server on 127.0.0.1."""
import collections
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import pytest

from experiments.runs.provenance import RUN_FILE
from tests.helpers import ROOT, assert_complete_run, assert_usage_error, deterministic_rows, made_once, run_cli, \
    rows_done, run_module

pytest.importorskip("ray.tune")
psutil = pytest.importorskip("psutil")
from tests.listeners import ListenerPoll  # noqa: E402

SMALL = ("--batch-size", "200", "--num-envs", "4")
EPOCHS = 40
GRID = ("--grid", "lr=0.02")
VARIANT = "lr=0.02"
"""The interrupted sweeps and their reference: one variant of a grid, not the default lr."""
RUNS = [f"{VARIANT}/seed-0", f"{VARIANT}/seed-1"]


def sweep_command(*args):
    return [sys.executable, "-m", "experiments.sweep", *args]


def sessions(run_dir):
    with open(os.path.join(run_dir, RUN_FILE)) as f:
        return json.load(f)["sessions"]


def assert_same_runs(root, reference, keys):
    for key in keys:
        assert deterministic_rows(os.path.join(root, key, "progress.csv")) == \
            deterministic_rows(os.path.join(reference, key, "progress.csv")), key


def events(run_dir):
    """Every summary value of a run folder's event files, oldest file first, in the order written."""
    import glob

    from blocs.tf1 import tf1

    values = []
    for path in sorted(glob.glob(os.path.join(run_dir, "events.out.tfevents.*")), key=os.path.getmtime):
        for event in tf1.train.summary_iterator(path):
            values += list(event.summary.value)
    return values


def hparams_end_status(run_dir):
    """The status of the last HParams session end written in ``run_dir``, by name (STATUS_SUCCESS...)."""
    from tensorboard.plugins.hparams import api_pb2, metadata

    ends = [metadata.parse_session_end_info_plugin_data(v.metadata.plugin_data.content).status
            for v in events(run_dir) if v.tag == metadata.SESSION_END_INFO_TAG]
    return api_pb2.Status.Name(ends[-1])


def final_scalar(run_dir, tag):
    return [v.simple_value for v in events(run_dir) if v.tag == tag][-1]


def ray_env(ray_tmp, **extra):
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    return {**env, "RAY_TMPDIR": ray_tmp, "RAY_USAGE_STATS_ENABLED": "0", **extra}


@pytest.fixture
def ray_tmp():
    """A Ray temp root of this test's own (short: Ray's socket paths must fit), removed afterwards."""
    path = tempfile.mkdtemp(prefix="rt", dir="/tmp")
    yield path
    shutil.rmtree(path, ignore_errors=True)


def interrupt_when(proc, ready, timeout=300):
    """SIGINT to the sweep process once ``ready()``; its (stdout, stderr) after it exits."""
    try:
        deadline = time.monotonic() + timeout
        while not ready():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the sweep made no progress in time"
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        return proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The reference: the same sweep as the interrupted ones, run through on the local backend (once for every
    test of the run: do not change it)."""
    def make(logdir):
        result = run_cli("experiments.sweep", *SMALL, "--epochs", EPOCHS, *GRID, "--seeds", "0-1", "--workers", "2",
                         "--logdir", logdir, "--name", "s")
        assert result.returncode == 0, result.stdout + result.stderr

    logdir, _ = made_once(tmp_path_factory, "uninterrupted-sweep", make)
    return logdir / "s"


@pytest.mark.slow
def test_a_local_sweep_stopped_by_ctrl_c_resumes_to_the_uninterrupted_result(uninterrupted, tmp_path):
    root = tmp_path / "s"
    proc = subprocess.Popen(sweep_command(*SMALL, "--epochs", str(EPOCHS), *GRID, "--seeds", "0-1", "--workers", "1",
                                          "--logdir", str(tmp_path), "--name", "s"),
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out, err = interrupt_when(proc, lambda: rows_done(root / RUNS[0]) >= 3)
    assert proc.returncode == 130, (out, err)
    assert "--resume" in err.strip().splitlines()[-1] and "Traceback" not in err
    stopped = root / RUNS[0]
    assert 3 <= rows_done(stopped) < EPOCHS and not (root / RUNS[1]).exists()
    assert [s["status"] for s in sessions(stopped)] == ["stopped"]
    assert hparams_end_status(stopped) == "STATUS_RUNNING" and final_scalar(stopped, "summary/interrupted") == 1.0

    # A copy whose stopped run lost progress rows the checkpoint has: that run is refused with the check of
    # train --resume, and its progress.csv is left as it was; the other run starts.
    damaged = tmp_path / "damaged"
    shutil.copytree(root, damaged)
    progress_csv = damaged / RUNS[0] / "progress.csv"
    done = json.loads((damaged / RUNS[0] / "checkpoints" / "last.json").read_text())["epochs_done"]
    lines = progress_csv.read_text().splitlines(keepends=True)
    progress_csv.write_text("".join(lines[:done]))  # the header and epochs 0 .. done-2
    before = progress_csv.read_bytes()
    refused = run_cli("experiments.sweep", "--resume", damaged, "--workers", "2")
    assert refused.returncode == 1, refused.stdout + refused.stderr
    assert (f"failed {RUNS[0]}: {progress_csv} has {done - 1} row(s) but the checkpoint has {done} epoch(s); rows "
            f"are missing, so the run is not resumed") in refused.stdout, refused.stdout
    assert progress_csv.read_bytes() == before
    assert_complete_run(damaged / RUNS[1], epochs=EPOCHS)

    # The resumed sweep in this process (its runs still have processes of their own): only the Ctrl-C above
    # needs a process of its own.
    result = run_cli("experiments.sweep", "--resume", root)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 finished run(s) kept, 1 continue from their last checkpoint, 1 start" in result.stdout
    assert_same_runs(root, uninterrupted, RUNS)
    assert [s["status"] for s in sessions(stopped)] == ["stopped", "finished"]
    assert hparams_end_status(stopped) == "STATUS_SUCCESS" and final_scalar(stopped, "summary/interrupted") == 0.0
    assert final_scalar(stopped, "summary/epochs") == EPOCHS

    again = run_cli("experiments.sweep", "--resume", root)  # nothing left to do: all kept
    assert again.returncode == 0 and "2 finished run(s) kept, 0 continue" in again.stdout
    assert_usage_error(run_cli("experiments.sweep", "--resume", root, "--lr", "0.5"),
                       "only --backend, --workers, --ray-address and --storage may be given with it, not --lr")
    assert_usage_error(run_cli("experiments.sweep", "--resume", tmp_path), "has no sweep.json")


@pytest.mark.slow
def test_a_ray_sweep_stopped_by_ctrl_c_resumes_to_the_uninterrupted_result_on_loopback(uninterrupted, tmp_path,
                                                                                       ray_tmp):
    root = tmp_path / "s"
    env = ray_env(ray_tmp)
    proc = subprocess.Popen(sweep_command(*SMALL, "--epochs", str(EPOCHS), *GRID, "--seeds", "0-1", "--workers", "1",
                                          "--backend", "ray", "--logdir", str(tmp_path), "--name", "s"),
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    with ListenerPoll(lambda: [proc.pid]) as poll:
        out, err = interrupt_when(proc, lambda: rows_done(root / RUNS[0]) >= 3)
    assert proc.returncode == 130, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("stopped: 0 of 2 runs finished; resume with: "), err
    assert lines[0].endswith(f"-m experiments.sweep --resume {root}")
    assert {name for _, _, name in poll.seen} >= {"gcs_server", "raylet"}, poll.seen  # the poll saw Ray
    assert not poll.outside, f"Ray listened beyond loopback: {sorted(poll.outside)}"
    stopped = root / RUNS[0]
    assert 3 <= rows_done(stopped) < EPOCHS
    assert [(s["status"], s["reason"]) for s in sessions(stopped)] == \
        [("stopped", "the sweep was interrupted; its trial was stopped by Ray")]

    result = run_module("experiments.sweep", "--resume", str(root), "--workers", "2", env=env, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 finished run(s) kept, 1 continue from their last checkpoint, 1 start; on Ray" in result.stdout
    assert "sweep finished: 2 done, 0 running, 0 failed of 2" in result.stdout
    # The Ray backend gives the local backend's layout and numbers: the run stopped and continued, and the one
    # started by the resumed sweep.
    assert sorted(os.listdir(root)) == [VARIANT, "sweep.json"]
    assert sorted(os.listdir(root / VARIANT)) == ["seed-0", "seed-1"]
    for key in RUNS:
        assert_complete_run(root / key, epochs=EPOCHS)
        assert json.loads((root / key / "config.json").read_text())["lr"] == 0.02
    assert_same_runs(root, uninterrupted, RUNS)
    assert [s["status"] for s in sessions(stopped)] == ["stopped", "finished"]
    assert all(s["ray_node_id"] for s in sessions(stopped))


@pytest.fixture
def cluster(ray_tmp):
    """A head and one added node (1 CPU each) on 127.0.0.1, in a process of its own; stopped at the end."""
    proc = subprocess.Popen([sys.executable, "-m", "tests.ray_cluster"], cwd=ROOT, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ray_env(ray_tmp))
    try:
        line = proc.stdout.readline()
        assert line, proc.stderr.read()
        info = json.loads(line)
        info.update(proc=proc, env=ray_env(ray_tmp, RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0"))
        yield info
    finally:
        try:
            proc.stdin.close()
            proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.mark.slow
def test_a_two_node_cluster_runs_the_sweep_and_a_lost_node_is_resumed(cluster, uninterrupted, tmp_path):
    env, address = cluster["env"], cluster["address"]
    nodes = {cluster["head"], cluster["worker"]}
    logdir, storage = tmp_path / "logs", tmp_path / "storage"
    with ListenerPoll(lambda: [cluster["proc"].pid]) as poll:
        for bad, message in (("127.0.0.1:1", "no Ray cluster answers there"), ("nope", "expected HOST:PORT")):
            assert_usage_error(run_module("experiments.sweep", *SMALL, "--backend", "ray", "--ray-address", bad,
                                          "--logdir", str(logdir), env=env), message)
            assert not logdir.exists()

        # 4 runs on both nodes; the trials report to a storage folder apart from the log dir.
        result = run_module("experiments.sweep", *SMALL, "--epochs", "3", "--seeds", "0-3", "--backend", "ray",
                            "--ray-address", address, "--storage", str(storage), "--logdir", str(logdir),
                            "--name", "four", env=env, timeout=600)
        assert result.returncode == 0, result.stdout + result.stderr
        used = collections.Counter()
        for seed in range(4):
            run = logdir / "four" / "base" / f"seed-{seed}"
            assert rows_done(run) == 3
            assert json.loads((run / "checkpoints" / "last.json").read_text())["epochs_done"] == 3
            (session,) = sessions(run)
            assert session["status"] == "finished" and session["ray_node_id"] in nodes
            used[session["ray_node_id"]] += 1
        assert set(used) == nodes, "the runs did not use both nodes"
        assert any(name.startswith("checkpoint_") for _, _, names in os.walk(storage) for name in names) or \
            any(d.startswith("checkpoint_") for _, dirs, _ in os.walk(storage) for d in dirs)
        assert sorted(os.listdir(logdir)) == ["four"]  # nothing of Tune's in the log dir
        plot = run_cli("experiments.plot", logdir / "four", "--where", "--out", tmp_path / "p.png")
        assert plot.returncode == 0, plot.stderr
        row = [line for line in plot.stdout.splitlines() if line.startswith("| base |")][0]
        # How many runs each node took depends on when its reused worker process came free: the table must
        # say what the runs' own run.json say.
        assert all(f"(Ray node {node[:8]}) x{count}" in row for node, count in used.items()), row
        assert "ran_on" in (tmp_path / "p.csv").read_text().splitlines()[0]

        # --ray-address auto; the added node is lost while a run trains on it.
        root = logdir / "lost"
        proc = subprocess.Popen(sweep_command(*SMALL, "--epochs", str(EPOCHS), *GRID, "--seeds", "0-1",
                                              "--backend", "ray", "--ray-address", "auto", "--logdir", str(logdir),
                                              "--name", "lost"),
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)

        def on_worker():
            for key in RUNS:
                run = root / key
                try:
                    if rows_done(run) >= 2 and sessions(run)[-1]["ray_node_id"] == cluster["worker"]:
                        return key
                except (OSError, ValueError, KeyError, IndexError):
                    pass
            return None

        try:
            deadline = time.monotonic() + 300
            while not (lost := on_worker()):
                assert proc.poll() is None, proc.communicate()
                assert time.monotonic() < deadline, "no run reached the added node in time"
                time.sleep(0.2)
            cluster["proc"].stdin.write("remove-worker\n")
            cluster["proc"].stdin.flush()
            out, err = proc.communicate(timeout=600)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert not poll.outside, f"the cluster listened beyond loopback: {sorted(poll.outside)}"
    assert {name for _, _, name in poll.seen} >= {"gcs_server", "raylet"}, poll.seen
    assert proc.returncode == 1, (out, err)
    assert f"FAILED {lost}: lost with its Ray node" in err and "--resume" in err and "Traceback" not in err
    lost_run = root / lost
    assert 2 <= rows_done(lost_run) < EPOCHS
    assert sessions(lost_run)[-1]["status"] == "failed"

    result = run_module("experiments.sweep", "--resume", str(root), "--ray-address", "auto", env=env, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "1 finished run(s) kept, 1 continue from their last checkpoint, 0 start" in result.stdout
    assert_same_runs(root, uninterrupted, [lost])  # as if it had run through
    assert [s["status"] for s in sessions(lost_run)] == ["failed", "finished"]
    assert sessions(lost_run)[-1]["ray_node_id"] == cluster["head"]


@pytest.mark.parametrize("args, message", [
    (("--backend", "ray", "--storage", "nope://bucket/x"), "--storage 'nope://bucket/x'"),
    (("--storage", "elsewhere"), "--storage needs --backend ray"),
    (("--backend", "ray", "--storage", "a-file"), "is a file; give a folder (made if missing) or a URI"),
    (("--backend", "ray", "--storage", "a-file/under"), "is a file; give a folder (made if missing) or a URI"),
    (("--backend", "ray", "--ray-address", "127.0.0.1:notaport"), "expected HOST:PORT"),
])
def test_bad_cluster_flags_are_one_line_exit_2_nothing_written(tmp_path, args, message):
    (tmp_path / "a-file").write_text("not a folder")
    logdir = tmp_path / "logs"
    args = [str(tmp_path / a) if a.startswith("a-file") else a for a in args]
    result = run_module("experiments.sweep", *SMALL, "--logdir", str(logdir), *args, cwd=ROOT,
                        env={k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"})
    assert_usage_error(result, message)
    assert not logdir.exists()


@pytest.mark.slow
def test_ray_trials_of_the_sweep_script_import_an_env_of_the_folder_it_was_typed_in(tmp_path, ray_tmp):
    """``reinforce-sweep --backend ray`` from a user's folder: the trials, in Ray's worker processes, import the
    user's env package from there, as they do under ``python -m``."""
    from tests.scripts import MY_ENV, run_script

    (tmp_path / "mypkg").mkdir()
    (tmp_path / "mypkg" / "__init__.py").write_text("")
    (tmp_path / "mypkg" / "myenv.py").write_text(MY_ENV)
    result = run_script("sweep", "--env", "mypkg.myenv:MyEnv-v0", "--epochs", "2", *SMALL, "--seeds", "0-1",
                        "--workers", "1", "--backend", "ray", "--logdir", "logs", "--name", "mine", cwd=tmp_path,
                        env=ray_env(ray_tmp))
    assert result.returncode == 0, result.stderr
    assert len(sorted((tmp_path / "logs" / "mine").glob("*/seed-*/progress.csv"))) == 2


@pytest.mark.slow
def test_a_local_sweep_stopped_by_sigterm_exits_143_and_speaks_of_sigterm(tmp_path):
    root = tmp_path / "s"
    proc = subprocess.Popen(sweep_command(*SMALL, "--epochs", str(EPOCHS), "--seeds", "0", "--workers", "1",
                                          "--logdir", str(tmp_path), "--name", "s"),
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 180
        while rows_done(root / "base" / "seed-0") < 2:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the sweep made no progress in time"
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 143, (out, err)
    assert "interrupted by SIGTERM" in err and "Ctrl-C" not in err and "Traceback" not in err, err
    assert "--resume" in err.strip().splitlines()[-1]
