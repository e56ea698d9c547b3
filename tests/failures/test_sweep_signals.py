"""A sweep's driver stopped by a signal, on either backend: SIGINT exits 130, SIGTERM 143 and speaks of SIGTERM
(Ray takes SIGTERM over as it starts, with a bare exit and a C++ stack dump of its own, and Tune stops its
trials on SIGINT only). The local backend's SIGTERM is tested in tests/commands/test_sweep_cluster.py."""
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import pytest

from tests.helpers import ROOT, rows_done

pytest.importorskip("ray.tune")

SMALL = ("--batch-size", "200", "--num-envs", "4", "--hidden", "8")


@pytest.fixture
def ray_env():
    """The environment of a sweep with a local Ray of its own, whose temp root (short: Ray's socket paths must
    fit) is removed afterwards."""
    root = tempfile.mkdtemp(prefix="rt", dir="/tmp")
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    yield {**env, "RAY_TMPDIR": root, "RAY_USAGE_STATS_ENABLED": "0"}
    shutil.rmtree(root, ignore_errors=True)


@pytest.mark.slow
@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)], ids=["SIGTERM", "SIGINT"])
def test_a_ray_sweep_stopped_by_a_signal_exits_128_plus_its_number(tmp_path, ray_env, signum, code):
    proc = subprocess.Popen([sys.executable, "-m", "experiments.sweep", *SMALL, "--epochs", "40", "--seeds", "0-1",
                             "--workers", "1", "--backend", "ray", "--logdir", str(tmp_path), "--name", "s"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ray_env)
    try:
        deadline = time.monotonic() + 300
        while rows_done(tmp_path / "s" / "base" / "seed-0") < 2:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the sweep made no progress in time"
            time.sleep(0.2)
        proc.send_signal(signum)  # to the driver only
        out, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == code, (out, err)
    assert "Traceback" not in err and "received at time" not in err, err  # no stack dump of Ray's
    assert "Ctrl-C again" not in err
    assert err.strip().splitlines()[-1].startswith("stopped: ") and "--resume" in err.strip().splitlines()[-1]
    assert "interrupted (1), completed epochs kept: base/seed-0" in out
