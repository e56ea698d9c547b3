"""``run.json``: every run folder says where, from what code and how each of its sessions ran."""
import json
import os
import shutil
import socket
import subprocess
import sys

import pytest

from experiments.runs import provenance
from tests.helpers import ROOT, run_cli


def sessions(run_dir):
    return json.loads((run_dir / provenance.RUN_FILE).read_text())["sessions"]


def test_a_session_is_written_when_it_starts_and_completed_when_it_ends(tmp_path):
    session = provenance.Session(str(tmp_path), "python -m experiments.train --epochs 3", sweep_run="base/seed-0")
    (record,) = sessions(tmp_path)
    assert record["status"] == "running" and record["ended"] is None
    assert record["command"] == "python -m experiments.train --epochs 3" and record["sweep_run"] == "base/seed-0"
    assert record["host"] == socket.gethostname() and record["ray_node_id"] is None
    import gymnasium
    import numpy
    assert record["versions"]["numpy"] == numpy.__version__
    assert record["versions"]["gymnasium"] == gymnasium.__version__
    assert record["versions"]["python"] == ".".join(map(str, sys.version_info[:3]))
    session.end("failed", "unknown env id 'Nope-v0'")
    (record,) = sessions(tmp_path)
    assert (record["status"], record["reason"]) == ("failed", "unknown env id 'Nope-v0'")
    assert record["ended"] >= record["started"]
    with pytest.raises(ValueError):
        session.end("done")


def test_a_later_session_is_appended_and_an_unended_one_is_marked(tmp_path):
    provenance.Session(str(tmp_path), "first")  # never ended: its process was killed
    provenance.Session(str(tmp_path), "second").end("finished")
    first, second = sessions(tmp_path)
    assert (first["command"], first["status"], first["reason"]) == ("first", "stopped", provenance.UNRECORDED)
    assert (second["command"], second["status"]) == ("second", "finished")
    assert provenance.close_open_session(str(tmp_path), "failed", "lost") is False  # nothing open


def test_the_git_state_is_this_checkout(tmp_path):
    state = provenance.git_state()
    head = subprocess.run(["git", "-C", ROOT, "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    assert state["commit"] == head.stdout.strip() and isinstance(state["dirty"], bool)
    assert provenance.git_state(str(tmp_path)) == {"commit": None, "dirty": None}  # not a checkout


def test_where_names_the_host_and_the_ray_node():
    assert provenance.where({"host": "gpu-3", "ray_node_id": "0123456789abcdef"}) == "gpu-3 (Ray node 01234567)"
    assert provenance.where({"host": "laptop", "ray_node_id": None}) == "laptop"
    assert provenance.where(None) == "?"


def test_training_and_its_resume_each_add_a_session(finished_run, tmp_path):
    (first,) = sessions(finished_run)
    assert first["status"] == "finished" and first["reason"] is None
    assert first["command"].startswith("python -m experiments.train --epochs 3")
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    result = run_cli("experiments.train", "--resume", str(run), "--epochs", "4")
    assert result.returncode == 0, result.stderr
    before, after = sessions(run)
    assert before == first
    assert after["status"] == "finished" and after["command"].endswith(f"--resume {run} --epochs 4")
    assert os.path.exists(run / "config.json")
