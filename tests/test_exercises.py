"""The exercises (``python -m experiments.bisect --exercise PART=module:function``): for each of the seven
parts, a correct solution passes and one with a typical mistake fails, in the exercise's words; the stubs
say they are not filled in yet. The contract checks run in this process; the learning check runs on a
trivial criterion here, and on the real one in the slow tests."""
import concurrent.futures as futures
import importlib.util
import os

import pytest

from agents.reference_names import PART_NAMES
from experiments import bisect
from experiments.debugging import contracts, exercises
from experiments.cli import run_main
from tests import exercise_solutions as solutions
from tests.helpers import ROOT

CASES = {
    # part: (correct solution, wrong solution, what the report says about the wrong one)
    "returns": ("returns", "returns_full", "weighted by the rewards from t on (the reward-to-go)"),
    "batching": ("batching", "batching_front_padded", "each row's steps in order from its start"),
    "loss": ("loss", "loss_ascending", "its gradient points the wrong way"),
    "placeholders": ("placeholders", "placeholders_float_actions", "placeholders.act: expected dtype int32"),
    "optimizer": ("optimizer", "optimizer_ascending", "one step must lower the loss"),
    "policy": ("policy", "policy_logits_as_logp", "a log-probability, so it must be <= 0"),
    "collector": ("Collector", "CollectorNextObs", "obs[t] must be s_t, the observation a_t was chosen from"),
}

QUICK = ("--seeds", "0", "--epochs", "5", "--goal", "0", "--batch-size", "200", "--num-envs", "4")
"""A trivial learning criterion (any return passes once 5 epochs are averaged): it runs the part for real."""


def test_every_part_is_an_exercise_with_a_stub():
    assert sorted(exercises.ORDER) == sorted(PART_NAMES) == sorted(CASES) == sorted(contracts.CHECKS)
    for part in exercises.ORDER:
        assert os.path.isfile(os.path.join(ROOT, "docs", "exercises", f"{part}.py")), part


@pytest.mark.parametrize("part", list(CASES))
def test_a_correct_solution_honours_the_contract_and_a_wrong_one_is_named(part):
    good, bad, message = CASES[part]
    report = contracts.check_contract(part, getattr(solutions, good))
    assert len(report.passed) >= 2, report.passed
    with pytest.raises(contracts.ContractFailure) as failure:
        contracts.check_contract(part, getattr(solutions, bad))
    assert message in str(failure.value)


@pytest.mark.parametrize("part", list(CASES))
def test_the_reference_and_project_parts_honour_the_contracts(part):
    """The contracts are the signatures the bisect already holds every part to, so its own parts meet them."""
    from agents import project_parts, reference

    ours = {"collector": reference.Collector, **{p: getattr(reference, p) for p in CASES if p != "collector"}}
    contracts.check_contract(part, ours[part])
    contracts.check_contract(part, project_parts.parts()[part])


@pytest.mark.parametrize("part", list(CASES))
def test_the_stub_says_it_is_not_filled_in(part):
    spec = importlib.util.spec_from_file_location(f"stub_{part}", os.path.join(ROOT, "docs", "exercises", f"{part}.py"))
    stub = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(stub)
    factory = getattr(stub, CASES[part][0])
    with pytest.raises(contracts.ContractFailure, match="raised NotImplementedError .*: fill in the stub first"):
        contracts.check_contract(part, factory)


def run_exercise(capsys, *args):
    """The command in this process, its seeds on a thread: (exit code, stdout, stderr lines)."""
    with futures.ThreadPoolExecutor(1) as pool:
        code = run_main(lambda argv: bisect.main(argv, pool=pool), list(args), prog=bisect.PROG)
    out, err = capsys.readouterr()
    return code, out, err.strip().splitlines()


@pytest.mark.parametrize("part", list(CASES))
def test_the_command_passes_a_correct_solution(capsys, part):
    spec = f"tests.exercise_solutions:{CASES[part][0]}"
    code, out, err = run_exercise(capsys, *QUICK, "--exercise", f"{part}={spec}")
    assert code == 0, (out, err)
    assert f"exercise {part} ({spec})" in out and "contract: ok" in out
    assert "verdict: PASS" in out


def test_the_command_names_the_contract_a_wrong_solution_breaks(capsys):
    code, out, err = run_exercise(capsys, *QUICK, "--exercise", "returns=tests.exercise_solutions:returns_full")
    assert code == 1, (out, err)
    assert "contract: FAIL: returns: step t must be weighted by the rewards from t on" in out
    assert "learning:" not in out  # a broken contract is reported before any training


def test_exercise_is_one_part_alone(capsys):
    code, out, err = run_exercise(capsys, "--exercise", "returns=tests.exercise_solutions:returns",
                                  "--part", "loss=tests.exercise_solutions:loss")
    assert code == 2 and len(err) == 1 and "--exercise checks one part alone" in err[0], err


@pytest.mark.slow
def test_a_correct_solution_passes_the_real_criterion(capsys):
    """The default learning check: the part alone in the reference reaches 195 within 50 epochs on seeds 0-2."""
    code, out, err = run_exercise(capsys, "--workers", "2", "--exercise", "policy=tests.exercise_solutions:policy")
    assert code == 0, (out, err)
    assert "verdict: PASS" in out and "seeds 0,1,2" in out


@pytest.mark.slow
def test_a_silent_mistake_fails_the_learning_check(capsys):
    """Actions from a frozen copy of the initial policy: every contract holds, only learning shows it."""
    code, out, err = run_exercise(capsys, "--seeds", "0", "--exercise",
                                  "policy=tests.exercise_solutions:policy_stale_sampler")
    assert code == 1, (out, err)
    assert "contract: ok    actions are sampled from pi(.|s)" in out
    assert "verdict: FAIL. Your policy passes every contract check, but the reference does not learn with it" in out
