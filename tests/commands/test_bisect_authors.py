"""``experiments.bisect`` for part authors: what a part may return, what its errors say, and the report's
numbers (no training here unless marked slow)."""
import concurrent.futures as futures
import io
import time

import pytest

from agents.reference import harness
from experiments import bisect
from experiments.bisect_lab import engine, flags, report
from experiments.bisect_lab.plan import candidate_sources, plan_checks


def test_the_seconds_column_adds_up_to_the_bisect(monkeypatch):
    """Each check's seconds are the wall-clock waited for it, so the column sums to the whole run, however
    the seeds overlapped in the workers."""
    def fake_run(assignment, settings, seed):
        time.sleep(0.3)
        return {"seed": seed, "result": harness.Result(seed, True, 20, 196.0, [], 0.3), "start": 0, "end": 0.3}

    monkeypatch.setattr(engine, "run_one", fake_run)
    plan = plan_checks(("policy", "loss"), candidate_sources({}, None), one_at_a_time=False)
    start = time.perf_counter()
    with futures.ThreadPoolExecutor(2) as pool:
        results = engine.run_checks(plan, flags.default_settings(), (0, 1, 2), pool, stop_at_first_failure=True,
                                    printer=report.Printer(io.StringIO()), workers=2)
    elapsed = time.perf_counter() - start
    seconds = [r.seconds for r in results]
    assert len(seconds) == 3 and all(s >= 0 for s in seconds)
    assert abs(sum(seconds) - elapsed) < 0.05
    assert 0.85 < elapsed < 3.0  # 9 runs of 0.3 s on 2 threads: about 1.5 s, never one run's 0.3 s per check


QUICK = ("--seeds", "0", "--epochs", "5", "--goal", "0", "--batch-size", "200", "--num-envs", "4")
"""A trivial criterion (any return passes once 5 epochs are averaged): quick, and enough to run the parts."""


def run_in_process(capsys, *args):
    """The command in this process, its seeds on a thread (no worker process to start): (code, out, err lines)."""
    from experiments.cli.arguments import run_main

    with futures.ThreadPoolExecutor(1) as pool:
        code = run_main(lambda argv: bisect.main(argv, pool=pool), list(args), prog=bisect.PROG)
    out, err = capsys.readouterr()
    return code, out, err.strip().splitlines()


@pytest.mark.parametrize("part, message", [
    ("loss=tests.author_parts:loss_without_gradient", "part 'loss': no gradient reaches the policy variables"),
    ("policy=tests.author_parts:policy_without_gradient",
     "part 'policy': no gradient flows from policy.logp to policy.variables"),
    ("optimizer=tests.author_parts:optimizer_without_variables", "part 'optimizer': raised ValueError"),
])
def test_a_missing_gradient_is_blamed_on_the_part_that_cut_it(capsys, part, message):
    code, out, err = run_in_process(capsys, *QUICK, "--part", part, "--order", part.split("=")[0])
    assert code == 2, (out, err)
    assert len(err) == 1 and message in err[0], err
    assert err[0].endswith(f"(user {part.split('=')[1]})")


def test_a_collector_may_return_lists_from_a_generator(capsys):
    code, out, err = run_in_process(capsys, *QUICK, "--part", "collector=tests.author_parts:ListCollector",
                                    "--order", "collector,batching")
    assert code == 0, err
    assert "verdict: all parts pass." in out
