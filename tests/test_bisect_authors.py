"""``experiments.bisect`` for part authors: what a part may return, what its errors say, and the report's
numbers (no training here unless marked slow)."""
import concurrent.futures as futures
import io
import time

from agents import reference
from experiments import bisect


def test_the_seconds_column_adds_up_to_the_bisect(monkeypatch):
    """Each check's seconds are the wall-clock waited for it, so the column sums to the whole run, however
    the seeds overlapped in the workers."""
    def fake_run(assignment, settings, seed):
        time.sleep(0.3)
        return {"seed": seed, "result": reference.Result(seed, True, 20, 196.0, [], 0.3), "start": 0, "end": 0.3}

    monkeypatch.setattr(bisect, "run_one", fake_run)
    plan = bisect.plan_checks(("policy", "loss"), bisect.candidate_sources({}, None), one_at_a_time=False)
    start = time.perf_counter()
    with futures.ThreadPoolExecutor(2) as pool:
        results = bisect.run_checks(plan, bisect.default_settings(), (0, 1, 2), pool, stop_at_first_failure=True,
                                    printer=bisect.Printer(io.StringIO()), workers=2)
    elapsed = time.perf_counter() - start
    seconds = [r.seconds for r in results]
    assert len(seconds) == 3 and all(s >= 0 for s in seconds)
    assert abs(sum(seconds) - elapsed) < 0.05
    assert 0.85 < elapsed < 3.0  # 9 runs of 0.3 s on 2 threads: about 1.5 s, never one run's 0.3 s per check
