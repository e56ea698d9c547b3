"""The learning check's floors: a run whose best moving average is below a floor after so many epochs stops
there, failed, and the first seed that fails decides a check (the others are not waited for)."""
import concurrent.futures as futures
import io
import math
import time

import pytest

from agents.reference import harness
from blocs.config import Config
from blocs.criterion import Criterion
from blocs.errors import ConfigError
from experiments import bisect
from experiments.bisect_lab import engine, flags, report
from experiments.bisect_lab.criteria import CHECKS
from experiments.bisect_lab.plan import Check, NotRun, Source


def test_a_floor_is_failed_below_it_and_only_at_its_epoch():
    criterion = Criterion(195.0, 5, ((10, 35.0), (30, 100.0)))
    assert criterion.below_floor(10, 34.9) == (10, 35.0)
    assert criterion.below_floor(10, 35.0) is None  # at the floor is not below it
    assert criterion.below_floor(9, 0.0) is None and criterion.below_floor(11, 0.0) is None
    assert criterion.below_floor(30, 99.0) == (30, 100.0)
    assert criterion.below_floor(10, float("nan")) == (10, 35.0)  # no finite average: below
    assert criterion.below_floor(10, -math.inf) == (10, 35.0)
    assert Criterion(195.0).below_floor(10, 0.0) is None  # no floors: never
    assert criterion.describe() == "5-epoch average >= 195"
    assert criterion.describe_floors() == ("; a run whose best average is below 35 after 10 epochs or 100 after 30 "
                                           "epochs stops there, failed")
    assert Criterion(195.0).describe_floors() == ""
    for floors in [((4, 10.0),), ((10, float("nan")),), ((10.5, 1.0),)]:
        with pytest.raises(ConfigError, match="invalid floor"):
            Criterion(195.0, 5, floors)


def test_a_reference_run_below_a_floor_stops_there():
    floor = (6, 1e9)  # out of reach: the run stops after 6 epochs, not at the end of its budget of 20
    settings = harness.Settings.from_config(Config(epochs=20, batch_size=200, num_envs=4), Criterion(1e9, 5, (floor,)))
    result = harness.train(harness.Parts(), settings, seed=0)
    assert not result.passed and result.below == floor and len(result.returns) == 6
    assert report.seed_cell(result) == f"fail@5 {result.best_average:.1f}"
    without = harness.train(harness.Parts(), settings.__class__(**{**settings.__dict__, "criterion": Criterion(1e9)}),
                            seed=0)
    assert without.below is None and len(without.returns) == 20
    assert without.returns[:6] == result.returns  # the same run, cut short
    assert report.seed_cell(without) == f"fail {without.best_average:.1f}"


def test_the_floors_are_the_quick_checks_and_hold_only_for_its_settings():
    def floors(*argv):
        return flags.settings_from_args(bisect.build_parser().parse_args(list(argv))).criterion.floors

    assert floors() == CHECKS["quick"].floors and floors()
    assert floors("--goal", "150") == floors("--epochs", "40") == floors("--seeds", "5") == floors()
    for changed in [("--lr", "0.03"), ("--batch-size", "2000"), ("--num-envs", "4"), ("--window", "3"),
                    ("--hidden-sizes", "32"), ("--gamma", "0.99"), ("--env", "CartPole-v1")]:
        assert floors(*changed) == (), changed
    assert floors("--check", "essay") == () and floors("--config", "essay-cartpole") == ()


def _fake_run(assignment, settings, seed):
    """Seed 0 fails at once; the others would pass after a second."""
    if seed == 0:
        result = harness.Result(seed, False, None, 20.0, [20.0] * 10, 0.0, 2000, (10, 35.0))
    else:
        time.sleep(1.0)
        result = harness.Result(seed, True, 20, 196.0, [196.0] * 21, 1.0)
    return {"seed": seed, "result": result, "start": 0, "end": 0}


def test_the_first_failing_seed_decides_a_check_and_the_others_are_not_waited_for(monkeypatch):
    monkeypatch.setattr(engine, "run_one", _fake_run)
    check = Check("+ loss", ("loss",), (("loss", Source("project")),))
    out = io.StringIO()
    with futures.ThreadPoolExecutor(2) as pool:
        start = time.perf_counter()
        (result,) = engine.run_checks([check], flags.default_settings(), (0, 1, 2), pool, stop_at_first_failure=True,
                                      printer=report.Printer(out), workers=2)
        waited = time.perf_counter() - start
    assert waited < 0.8 and not result.passed  # seed 1's second was not waited for
    assert [type(r) for r in result.results] == [harness.Result, NotRun, NotRun]
    assert [report.seed_cell(r) for r in result.results] == ["fail@9 20.0", "-", "-"]
    assert "seed 0 fail@9 20.0" in out.getvalue() and "seed 2 -" in out.getvalue()
    assert report.finished_failures(result.results) == [result.results[0]]
    with futures.ThreadPoolExecutor(2) as pool:  # each part alone: every seed counts, all are waited for
        (alone,) = engine.run_checks([check], flags.default_settings(), (0, 1, 2), pool, stop_at_first_failure=False,
                                     printer=report.Printer(io.StringIO()), workers=2)
    assert [r.passed for r in alone.results] == [False, True, True]


@pytest.mark.slow
def test_a_part_that_never_learns_is_refused_at_the_first_floor_of_its_first_seed(capsys):
    """Actions from a frozen copy of the initial policy: seed 0 stops after 10 epochs, below 35; that decides,
    and the reference alone runs on seed 0 only."""
    from experiments.cli.arguments import run_main

    with futures.ThreadPoolExecutor(1) as pool:  # one seed at a time: seed 0 decides before 1 and 2 start
        code = run_main(lambda argv: bisect.main(argv, pool=pool),
                        ["--exercise", "policy=tests.exercise_solutions:policy_stale_sampler"], prog=bisect.PROG)
    out = capsys.readouterr().out
    assert code == 1, out
    mine = next(line for line in out.splitlines() if line.startswith("learning: your policy  "))
    assert "seed 0 fail@9 " in mine and "seed 1 -" in mine and "seed 2 -" in mine, mine
    alone = next(line for line in out.splitlines() if line.startswith("learning: reference alone"))
    assert "seed 0 pass@24" in alone and "seed 1" not in alone, alone
    assert "after 10 epochs, below 35; the reference alone passes on that seed)" in out
