"""The contract stage's worker (experiments.bisect_lab.contract_stage): a numpy part's imports no TensorFlow, from
its start to the end of its probe; a graph part's imports TensorFlow and the part's probes before the learner's
module, so that what the probe uses is the project's own whatever that module does."""
import pytest

from experiments.bisect_lab import contract_stage
from experiments.bisect_lab.engine import imported
from experiments.runs.workers import WorkerPool
from tests import stage_imports

WAIT = 120  # seconds: a guard against a worker that hangs, not a timing assertion


def test_a_pool_without_tensorflow_runs_its_jobs_in_workers_that_import_none():
    pool = WorkerPool(1, tensorflow=False)
    try:
        assert pool.submit(eval, "'tensorflow' in __import__('sys').modules").result(timeout=WAIT) is False
    finally:
        pool.shutdown(wait=True)


@pytest.mark.parametrize("part, solution, probes", [
    ("returns", "returns", "experiments.bisect_lab.numpy_contracts"),
    ("batching", "batching", "experiments.bisect_lab.numpy_contracts"),
    ("collector", "Collector", "experiments.bisect_lab.collector_contract"),
])
def test_a_numpy_parts_worker_imports_no_tensorflow(part, solution, probes):
    with contract_stage.stage_worker(part) as pool:
        assert imported(pool, "tests.stage_imports:loaded", WAIT) == []  # the learner's module, as the stage does
        reply = pool.submit(contract_stage.probe_part, part, f"tests.exercise_solutions:{solution}").result(WAIT)
        at_import, after_the_probe = pool.submit(stage_imports.loaded).result(timeout=WAIT)
    assert [entry for entry in reply["entries"] if entry[0] == "failed"] == []
    assert at_import == {**dict.fromkeys(stage_imports.WATCHED, False), probes: True}
    assert after_the_probe["tensorflow"] is False


def test_a_graph_parts_worker_imports_tensorflow_and_its_probes_before_the_learners_module():
    with contract_stage.stage_worker("loss") as pool:
        assert imported(pool, "tests.stage_imports:loaded", WAIT) == []
        at_import, _ = pool.submit(stage_imports.loaded).result(timeout=WAIT)
    assert at_import["tensorflow"] is True and at_import["experiments.bisect_lab.graph_probes"] is True
    assert at_import["experiments.bisect_lab.numpy_contracts"] is False  # only the part's own probes
