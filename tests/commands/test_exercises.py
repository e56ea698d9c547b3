"""The exercises (``python -m experiments.bisect --exercise PART=module:function``): for each of the seven
parts, a correct solution passes and one with a typical mistake fails, in the exercise's words; the stubs
say they are not filled in yet. The contract checks run in this process; the learning check runs on a
trivial criterion here, and on the real one in the slow tests."""
import ast
import concurrent.futures as futures
import importlib
import importlib.util
import os
import subprocess
import sys

import pytest

from agents.reference.names import PART_NAMES
from experiments import bisect
from experiments.bisect_lab import contracts, exercises
from experiments.cli.arguments import run_main
from tests import exercise_solutions as solutions
from tests import misbehaving_solutions as misbehaving
from tests.helpers import ROOT, without_tensorflow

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

WRONG = [
    # (part, wrong solution, what its message must say): one wrong part for every contract check
    ("returns", "returns_one_column", "expected weights of shape [2, 3] like rew"),
    ("returns", "returns_integers", "expected float weights"),
    ("returns", "returns_unmasked", "expected 0 on padding (where mask is 0): for rew [3, 7, 7] and mask [1, 0, 0]"),
    ("returns", "returns_full", "not the whole trajectory's return: for rew [1, 0, 2] and mask [1, 1, 1] (row 0)"),
    ("returns", "returns_padding_leaks", "padding leaked into a real step: for rew [3, 7, 7] and mask [1, 0, 0]"),
    ("returns", "returns_forward", "at gamma 0.5 expected Q = [1.5, 1, 2]"),
    ("returns", "returns_fixed_gamma", "the answer at gamma 0.5: use the gamma argument"),
    ("batching", "batching_float_actions", "batch.act"),
    ("batching", "batching_no_mask", "expected mask [[1, 1, 1], [1, 0, 0]]"),
    ("batching", "batching_front_padded", "each row's steps in order from its start"),
    ("loss", "loss_numpy", "expected a graph tensor"),
    ("loss", "loss_per_step", "expected a scalar (rank 0)"),
    ("loss", "loss_stop_gradient_on_logp", "no gradient reaches logp"),
    ("loss", "loss_unmasked", "changing log pi on the padding changed the loss"),
    ("loss", "loss_exp_logp", "with log pi set to 123 on the padding (where mask is 0) it came back"),
    ("loss", "loss_gradient_on_padding", "the gradient with respect to logp on the padding steps"),
    ("loss", "loss_ascending", "its gradient points the wrong way"),
    ("loss", "loss_unweighted", "on the real steps it must be the same negative multiple of each step's weight"),
    ("loss", "loss_mean_over_all_steps", "divides the real steps' sum by 6, not by 3 or 2 (the number of real steps"),
    ("placeholders", "placeholders_float_actions", "placeholders.act: expected dtype int32"),
    ("placeholders", "placeholders_identity",
     "placeholders.obs: expected a tf.compat.v1.placeholder (fed each update), got the output of an op of type"),
    ("placeholders", "placeholders_one_trajectory", "placeholders.mask: expected unknown N and T"),
    ("optimizer", "optimizer_none", "expected a graph op that takes one step when run, got NoneType"),
    ("optimizer", "optimizer_ascending", "one step must lower the loss"),
    ("optimizer", "optimizer_every_variable", "expected not_in_the_list to stay [0.5]"),
    ("policy", "policy_no_variables", "policy.variables: expected a non-empty list of tf.Variable"),
    ("policy", "policy_unused_variable", "expected a gradient for every one, got none for ['my_policy_extra/unused"),
    ("policy", "policy_logits_as_logp", "a log-probability, so it must be <= 0"),
    ("policy", "policy_shifted_logp", "summed over the 3 actions must be 1 in every state"),
    ("policy", "policy_actions_out_of_range", "sampled actions must lie in 0..2"),
    ("policy", "policy_greedy", "the sampled actions must follow pi(.|s)"),
    ("collector", "CollectorOneEnvAtATime", "act() takes the observations of all sub-envs, [3, 2] here"),
    ("collector", "CollectorNoCollect", "expected an object with a method collect(act, batch_size)"),
    ("collector", "CollectorFloatActions", "integer actions"),
    ("collector", "CollectorShort", "expected at least batch_size = 40 steps"),
    ("collector", "CollectorNextObs", "obs[t] must be s_t, the observation a_t was chosen from"),
    ("collector", "CollectorLastSteps", "every trajectory must start at a reset observation, step 0"),
    ("collector", "CollectorSwapped", "of one episode in order, got observations of steps [0, 2, 1"),
    ("collector", "CollectorDropsLast", "record every step from the reset to the end"),
    ("collector", "CollectorOtherAction", "act[t] must be the action act() returned for obs[t]"),
    ("collector", "CollectorNoReward", "rew[t] must be the reward of the step that took act[t] from obs[t]"),
    ("collector", "CollectorSwappedFlags", "terminated and truncated must be the env's flags"),
]
"""Every ``expect`` and ``raise ContractFailure`` of the contract modules that compares an answer has a wrong
part here that reaches it."""

QUICK = ("--seeds", "0", "--epochs", "5", "--goal", "0", "--batch-size", "200", "--num-envs", "4")
"""A trivial learning criterion (any return passes once 5 epochs are averaged): it runs the part for real."""


def test_every_part_is_an_exercise_with_a_stub():
    assert sorted(exercises.ORDER) == sorted(PART_NAMES) == sorted(CASES) == sorted(contracts.PROBE_MODULES) \
        == sorted(contracts.JUDGE_MODULES)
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


@pytest.mark.parametrize("part, wrong, message", WRONG, ids=[wrong for _, wrong, _ in WRONG])
def test_a_wrong_part_is_told_what_was_expected_and_what_came_and_they_differ(part, wrong, message):
    with pytest.raises(contracts.ContractFailure) as failure:
        contracts.check_contract(part, getattr(solutions, wrong))
    text, expected, got = str(failure.value), failure.value.expected, failure.value.got
    assert message in text, text
    assert expected is not None and got is not None, text
    assert expected != got, text
    assert expected in text and got in text, (expected, got, text)


def test_every_check_of_the_contracts_has_a_wrong_part_that_reaches_it():
    """The lines of the contract modules (the probes' and the judges' of experiments/bisect_lab/contracts.py) that
    fail a part (an ``expect`` or a ``raise``) are exactly the lines that the wrong parts of WRONG reach: a new
    check needs a wrong part, and its test."""
    checks = set()
    modules = sorted(set(contracts.PROBE_MODULES.values()) | set(contracts.JUDGE_MODULES.values()))
    for path in [importlib.import_module(name).__file__ for name in modules]:
        with open(path, encoding="utf-8") as f:
            tree = ast.parse(f.read())
        for function in ast.walk(tree):
            if not isinstance(function, ast.FunctionDef):
                continue
            for node in ast.walk(function):
                failing = (isinstance(node, ast.Call) and getattr(node.func, "id", None) == "expect") or (
                    isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call)
                    and getattr(node.exc.func, "id", None) in ("ContractFailure", "from_part_error"))
                if failing:
                    checks.add((path, node.lineno, node.end_lineno))
    reached = {}
    for part, wrong, _ in WRONG:
        with pytest.raises(contracts.ContractFailure) as failure:
            contracts.check_contract(part, getattr(solutions, wrong))
        lines = [(str(entry.path), entry.lineno + 1) for entry in failure.traceback]
        where = next(w for w in reversed(lines) if any(p == w[0] and a <= w[1] <= b for p, a, b in checks))
        reached[next(c for c in checks if c[0] == where[0] and c[1] <= where[1] <= c[2])] = wrong
    missing = sorted(checks - set(reached))
    assert not missing, f"checks of the contracts no wrong part reaches (file, lines): {missing}"


@pytest.mark.parametrize("part", list(CASES))
def test_the_reference_and_project_parts_honour_the_contracts(part):
    """The contracts are the signatures the bisect already holds every part to, so its own parts meet them."""
    from agents.reference import project_parts
    from agents.reference import parts as reference_parts

    ours = {p: getattr(reference_parts, "Collector" if p == "collector" else p) for p in CASES}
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


def test_a_learners_solution_files_are_ignored_by_git():
    """docs/exercises.md has the learner create my_<part>.py at the root: git status does not list them."""
    import shutil
    import subprocess

    if shutil.which("git") is None or not os.path.isdir(os.path.join(ROOT, ".git")) and not os.path.isfile(
            os.path.join(ROOT, ".git")):
        pytest.skip("not a git checkout, or no git on the PATH")
    result = subprocess.run(["git", "check-ignore", "--no-index", "my_returns.py", "my_collector.py"], cwd=ROOT,
                            capture_output=True, text=True)
    assert result.stdout.split() == ["my_returns.py", "my_collector.py"], result
    assert subprocess.run(["git", "check-ignore", "--no-index", "docs/exercises/returns.py"], cwd=ROOT).returncode == 1


def run_exercise(capsys, *args):
    """The command in this process, its seeds on a thread: (exit code, stdout, stderr lines)."""
    with futures.ThreadPoolExecutor(1) as pool:
        code = run_main(lambda argv: bisect.main(argv, pool=pool), list(args), prog=bisect.PROG)
    out, err = capsys.readouterr()
    return code, out, err.strip().splitlines()


@pytest.mark.slow
@pytest.mark.parametrize("part", list(CASES))
def test_the_command_passes_a_correct_solution(capsys, part):
    spec = f"tests.exercise_solutions:{CASES[part][0]}"
    code, out, err = run_exercise(capsys, *QUICK, "--exercise", f"{part}={spec}")
    assert code == 0, (out, err)
    assert f"exercise {part} ({spec})" in out and "contract: ok" in out
    assert "verdict: PASS" in out


@pytest.mark.slow
def test_the_command_names_the_contract_a_wrong_solution_breaks(capsys):
    code, out, err = run_exercise(capsys, *QUICK, "--exercise", "returns=tests.exercise_solutions:returns_full")
    assert code == 1, (out, err)
    assert "contract: FAIL: returns: step t must be weighted by the rewards from t on" in out
    assert "contract: ok    zero on padding\ncontract: FAIL: " in out  # the checks passed before it, listed
    assert "learning:" not in out  # a broken contract is reported before any training


WITHOUT_TENSORFLOW = without_tensorflow("experiments.bisect", "bisect")
"""The command with TensorFlow made unimportable in its own process (its worker processes import what they need)."""


@pytest.mark.parametrize("part", ["returns", "batching", "collector", pytest.param("loss", marks=pytest.mark.slow)])
def test_the_commands_own_process_checks_the_flags_and_judges_without_tensorflow(part):
    """The flags, the settings and the judge need no TensorFlow, for any part; a numpy part's worker needs none
    either (tests/units/test_contract_stage.py), so a wrong answer to one comes back at once."""
    wrong, message = CASES[part][1:]
    out = subprocess.run([sys.executable, "-c", WITHOUT_TENSORFLOW, "--exercise",
                          f"{part}=tests.exercise_solutions:{wrong}"], cwd=ROOT, capture_output=True, text=True,
                         timeout=200)
    assert out.returncode == 1, out.stderr
    assert "contract: FAIL: " in out.stdout and message in out.stdout, out.stdout
    assert out.stderr == ""


@pytest.mark.slow
def test_a_passing_exercise_reads_its_learning_checks_results_without_tensorflow():
    """The learning check's workers import TensorFlow; what they send back (the runs' results) does not need it."""
    out = subprocess.run([sys.executable, "-c", WITHOUT_TENSORFLOW, *QUICK, "--exercise",
                          "returns=tests.exercise_solutions:returns"], cwd=ROOT, capture_output=True, text=True,
                         timeout=200)
    assert out.returncode == 0, out.stderr
    assert "verdict: PASS" in out.stdout and out.stderr == ""


def test_exercise_is_one_part_alone(capsys):
    code, out, err = run_exercise(capsys, "--exercise", "returns=tests.exercise_solutions:returns",
                                  "--part", "loss=tests.exercise_solutions:loss")
    assert code == 2 and len(err) == 1 and "--exercise checks one part alone" in err[0], err


@pytest.mark.slow
def test_a_correct_solution_passes_the_real_criterion(capsys):
    """The default learning check (--check quick): the part alone in the reference reaches a 5-epoch average of
    195 within 80 epochs of 1000 env steps on seeds 0-2."""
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


def test_a_collector_whose_generator_raises_fails_its_contract_naming_the_call():
    """The trajectories a generator hands over are read in the call of collect(), not after it."""
    with pytest.raises(contracts.ContractFailure, match=r"^collect\(act, batch_size=40\), call 1 raised "
                                                        r"RuntimeError: the generator broke$"):
        contracts.check_contract("collector", misbehaving.CollectorGenerator)


@pytest.mark.slow
@pytest.mark.parametrize("part, solution, message", [
    ("returns", "returns_interrupting",
     "contract: FAIL: returns(rew, mask, gamma=0.5) raised KeyboardInterrupt: stop here"),
    ("returns", "returns_exiting",
     "contract: FAIL: returns(rew, mask, gamma=0.5) called sys.exit(0); a solution must raise or return, not exit "
     "the process"),
    ("collector", "CollectorGeneratorInterrupting",
     "contract: FAIL: collect(act, batch_size=40), call 1 raised KeyboardInterrupt: the generator broke"),
])
def test_a_solution_that_raises_keyboard_interrupt_or_exits_fails_its_contract(part, solution, message):
    """Its own KeyboardInterrupt is not a Ctrl-C, and its sys.exit must not end the command (with exit 0, as if
    it passed): both are the solution's failure, named. Through the command's entry, which handles the signals."""
    from tests.helpers import run_cli

    result = run_cli("experiments.bisect", *QUICK, "--exercise", f"{part}=tests.misbehaving_solutions:{solution}")
    assert result.returncode == 1, (result.stdout, result.stderr)
    assert message in result.stdout.splitlines(), result.stdout
    assert f"verdict: your {part} does not honour its contract yet" in result.stdout
    assert result.stderr == "" and "learning:" not in result.stdout


def test_the_loss_may_divide_by_the_trajectories_as_the_essay_does():
    report = contracts.check_contract("loss", solutions.loss_per_trajectory)
    assert report.passed[-1] == "its gradient's size divides by the number of trajectories"
    assert contracts.check_contract("loss", solutions.loss).passed[-1] == \
        "its gradient's size divides by the number of real steps"


@pytest.mark.parametrize("wrong", ["loss_ascending", "loss_unweighted", "loss_mean_over_all_steps"])
def test_a_wrong_loss_hears_its_symptom_not_the_formula(wrong):
    with pytest.raises(contracts.ContractFailure) as failure:
        contracts.check_contract("loss", getattr(solutions, wrong))
    assert "sum(" not in str(failure.value) and "-mask *" not in str(failure.value), str(failure.value)
