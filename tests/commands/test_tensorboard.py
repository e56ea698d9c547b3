"""TensorBoard for real: serve a short run on 127.0.0.1 and ask its HTTP API for the tags and the graph."""
import json
import subprocess
import sys
import time
import urllib.error
import urllib.parse
import urllib.request

import pytest

from blocs.metrics import SCALAR_TAGS
from experiments.runs.hparams import FINAL_TAGS
from experiments.screenshots import stop
from tests.helpers import free_port

STARTUP_TIMEOUT = 120


def get(url):
    with urllib.request.urlopen(url, timeout=10) as response:
        return response.read()


@pytest.fixture
def served_run(finished_run):
    """TensorBoard serving the shared 3-epoch run (it only reads the folder)."""
    logdir = finished_run.parent.parent
    run = f"{finished_run.parent.name}/{finished_run.name}"
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "tensorboard.main", "--logdir", str(logdir),
                             "--host", "127.0.0.1", "--port", str(port), "--reload_interval", "1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + STARTUP_TIMEOUT
        while True:
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            try:
                tags = json.loads(get(base + "/data/plugin/scalars/tags"))
                if run in tags and set(SCALAR_TAGS) <= set(tags[run]):
                    break
            except (urllib.error.URLError, ConnectionError):
                pass
            assert time.monotonic() < deadline, "TensorBoard did not serve the run in time"
            time.sleep(0.5)
        yield base, run, tags
    finally:
        stop(proc)


@pytest.mark.slow
def test_tensorboard_serves_tags_and_graph(served_run):
    base, run, tags = served_run
    # Every epoch's scalars, and the final metrics written once for the HParams dashboard.
    assert set(tags[run]) == set(SCALAR_TAGS) | set(FINAL_TAGS)
    series = json.loads(get(base + "/data/plugin/scalars/scalars?" +
                            urllib.parse.urlencode({"run": run, "tag": "returns/average"})))
    assert [point[1] for point in series] == [0, 1, 2]
    graph = get(base + "/data/plugin/graphs/graph?" + urllib.parse.urlencode({"run": run})).decode()
    for node in ("inputs/obs", "inputs/act", "inputs/q_values", "inputs/mask", "policy/dense_0/kernel",
                 "sample_action/action", "loss/pseudo_loss", "optimizer/train_op", "summaries/scalars"):
        assert f'name: "{node}"' in graph, node
    histograms = json.loads(get(base + "/data/plugin/histograms/tags"))[run]
    assert {"policy/dense_0/kernel", "actions/sampled", "weights/q_values"} <= set(histograms)
    text = json.loads(get(base + "/data/plugin/text/tags"))
    assert "config" in text[run]
