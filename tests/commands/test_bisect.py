"""``experiments.bisect``: the plan and verdict logic, a user's own parts, bad input, and (slow) the essay's
procedure on the project's parts and on every injected bug, in both modes."""
import collections.abc
import dataclasses
import hashlib
import io
import os
import pickle
import subprocess
import sys
import textwrap

import pytest

from agents.reference import harness
from agents.reference.injected_bugs import BUGS
from agents.reference.names import PART_NAMES
from experiments import bisect
from experiments.bisect_lab import engine, flags, limits, report
from experiments.bisect_lab.plan import CheckResult, Source, candidate_sources, plan_checks
from experiments.cli.arguments import run_main
from tests.helpers import ROOT, made_once, run_cli, run_module, without_tensorflow

SEEDS = (0, 1)
"""Seeds of the slow tests: fixed, and every one must pass (or fail) for the check to pass (or fail)."""


# --- plan and verdict, without training ------------------------------------------------------------------

def result(passed, seed=0, epoch=20, best=196.0):
    return harness.Result(seed, passed, epoch if passed else None, best, [], 1.0)


def test_the_part_names_are_the_fields_of_parts():
    assert PART_NAMES == tuple(f.name for f in dataclasses.fields(harness.Parts))


WITHOUT_TENSORFLOW = without_tensorflow("experiments.bisect", "bisect")
"""The command with TensorFlow made unimportable: any import of it fails with a traceback."""


@pytest.mark.parametrize("args, code, text", [
    (("--help",), 0, "--order PARTS"),
    (("--order", "policy,nope"), 2, "unknown part(s) nope; parts: placeholders, policy, loss"),
])
def test_help_and_bad_flags_answer_without_importing_tensorflow(args, code, text):
    out = subprocess.run([sys.executable, "-c", WITHOUT_TENSORFLOW, *args], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == code, out.stderr
    assert "Traceback" not in out.stderr
    assert text in out.stdout + out.stderr


def test_plans_of_both_modes():
    candidates = candidate_sources({"loss": "mine:loss"}, "next-obs")
    assert candidates["collector"] == Source("bug", "next-obs")
    assert candidates["loss"] == Source("user", "mine:loss")
    assert candidates["policy"] == Source("project")
    cumulative = plan_checks(("policy", "loss", "collector"), candidates, one_at_a_time=False)
    assert [c.label for c in cumulative] == ["reference alone", "+ policy", "+ loss", "+ collector"]
    assert [dict(c.assignment) for c in cumulative][-1] == {
        "policy": Source("project"), "loss": Source("user", "mine:loss"),
        "collector": Source("bug", "next-obs")}
    alone = plan_checks(("policy", "loss"), candidates, one_at_a_time=True)
    assert [dict(c.assignment) for c in alone] == [{}, {"policy": Source("project")},
                                                  {"loss": Source("user", "mine:loss")}]


def checked(plan, outcomes):
    return [CheckResult(check, [result(p, seed=s) for s, p in enumerate(row)], 1.0)
            for check, row in zip(plan, outcomes)]


def test_verdicts():
    settings = flags.default_settings()
    candidates = candidate_sources({}, None)
    plan = plan_checks(("policy", "loss", "returns"), candidates, one_at_a_time=False)
    code, text = report.verdict(checked(plan, [[True, True]] * 4), plan, settings, False)
    assert (code, text) == (0, "verdict: all parts pass.")
    code, text = report.verdict(checked(plan, [[True, True], [True, True], [True, False]]), plan, settings, False)
    assert code == 1
    assert text == ("verdict: suspect: loss (the check fails once it is inserted, after policy passed). "
                    "Not tried: returns.")
    code, text = report.verdict(checked(plan, [[True, False]]), plan, settings, False)
    assert code == 3 and "the reference alone fails the criterion" in text and "seed 1: best 196.0" in text
    alone = plan_checks(("policy", "loss", "returns"), candidates, one_at_a_time=True)
    code, text = report.verdict(checked(alone, [[True] * 2, [False, True], [True] * 2, [False] * 2]), alone,
                                settings, True)
    assert code == 1
    assert text == "verdict: suspects: policy, returns (fail alone in the reference); loss pass alone."


def test_the_default_check_is_quick_and_the_essays_is_an_option():
    """No flag: the quick check's budget and criterion; ``--check essay``: the essay's own (50 epochs of 5000
    env steps, 25 sub-envs, a 5-epoch average of 195), as the essay-cartpole preset and its target give it."""
    from experiments.bisect_lab.criteria import CHECKS, DEFAULT_CHECK
    from experiments.presets import PRESETS, TARGETS

    quick, essay = flags.default_settings(), flags.essay_settings()
    assert DEFAULT_CHECK == "quick"
    assert {name: getattr(quick, name) for name in CHECKS["quick"].changes} == CHECKS["quick"].changes
    assert (quick.criterion.goal, quick.criterion.window) == (CHECKS["quick"].goal, CHECKS["quick"].window)
    assert quick.epochs * quick.batch_size < essay.epochs * essay.batch_size / 3  # a fraction of the env steps
    assert (essay.epochs, essay.batch_size, essay.num_envs, essay.lr) == (50, 5000, 25, 0.01)
    assert (essay.criterion.goal, essay.criterion.window) == (195.0, 5)
    from_preset = flags.settings_from_args(bisect.build_parser().parse_args(["--config", "essay-cartpole"]))
    assert from_preset == essay and TARGETS["essay-cartpole"].criterion == essay.criterion
    assert PRESETS["essay-cartpole"].epochs == essay.epochs


def test_check_and_config_together_are_refused(capsys):
    code, out, err = run_command(capsys, "--check", "essay", "--config", "essay-cartpole")
    assert code == 2 and len(err) == 1
    assert "--check essay and --config essay-cartpole: choose one" in err[0]


def test_inject_list_names_every_bug_and_its_part():
    out = run_cli("experiments.bisect", "--inject", "list")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert len(lines) == len(BUGS)
    for line, (name, bug) in zip(lines, BUGS.items()):
        assert line.split()[:2] == [name, bug.part]


USER_MODULE = textwrap.dedent('''
    """A user's own collector: the reference's, leaving a mark for every batch it collects."""
    from agents.reference.parts import Collector

    class CountingCollector(Collector):
        def collect(self, act, batch_size):
            with open("collected.txt", "a") as f:
                f.write("batch\\n")
            return super().collect(act, batch_size)
''')

QUICK = ("--seeds", "0", "--epochs", "5", "--goal", "0", "--batch-size", "200", "--num-envs", "4")
"""A trivial criterion (any return passes once 5 epochs are averaged): quick, and enough to run the parts."""


@pytest.fixture
def user_folder(tmp_path):
    (tmp_path / "myparts.py").write_text(USER_MODULE)
    return tmp_path


@pytest.mark.slow
def test_a_users_part_from_the_working_directory_is_used(user_folder):
    out = run_cli("experiments.bisect", *QUICK, "--order", "collector",
                  "--part", "collector=myparts:CountingCollector", cwd=user_folder)
    assert out.returncode == 0, out.stderr
    # 5 epochs in the check that inserts it, none in the reference's check: the mark proves it ran
    assert (user_folder / "collected.txt").read_text().splitlines() == ["batch"] * 5
    assert "user myparts:CountingCollector" in out.stdout
    assert "verdict: all parts pass." in out.stdout


class SharedCache(collections.abc.MutableMapping):
    """The bisect's cache of check outcomes as files in a folder, which the xdist workers of a test run share."""

    def __init__(self, folder):
        self.folder = folder

    def _path(self, key):
        return self.folder / (hashlib.sha256(repr(key).encode()).hexdigest() + ".pickle")

    def __getitem__(self, key):
        try:
            stored, value = pickle.loads(self._path(key).read_bytes())
        except FileNotFoundError:
            raise KeyError(key) from None
        assert stored == key, (stored, key)
        return value

    def __setitem__(self, key, value):
        path = self._path(key)
        partial = path.with_name(f"{path.name}.{os.getpid()}")
        partial.write_bytes(pickle.dumps((key, value)))
        os.replace(partial, path)  # another worker reads all of it or nothing

    def __delitem__(self, key):
        self._path(key).unlink()

    def __iter__(self):
        for path in sorted(self.folder.glob("*.pickle")):
            yield pickle.loads(path.read_bytes())[0]

    def __len__(self):
        return len(list(self.folder.glob("*.pickle")))


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """Runs are deterministic, so the checks the tests share (the reference, honest prefixes) run once in the
    test run, also when its tests are shared out to several xdist workers."""
    folder, _ = made_once(tmp_path_factory, "bisect-cache", lambda folder: None)
    return SharedCache(folder)


def run_command(capsys, *args, pool=None, cache=None):
    """The command in this process (the worker pool is shared): (exit code, stdout, stderr lines)."""
    try:
        code = run_main(lambda argv: bisect.main(argv, pool=pool, cache=cache), list(args), prog=bisect.PROG)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err.strip().splitlines()


@pytest.mark.parametrize("part, message", [
    ("collector=tests.user_parts:WrongShapeCollector",
     "part 'collector': collect()[0].obs: expected shape [L, 4], got shape ["),
    ("collector=tests.user_parts:NoCollect",
     "part 'collector': collector: expected a method collect(), got NoCollect without a callable collect"),
    ("loss=tests.user_parts:vector_loss", "part 'loss': loss: expected a tensor of rank 0 [], got rank 2"),
    ("policy=tests.user_parts:policy_without_action",
     "part 'policy': policy: expected an object with attribute(s) logp, action, variables, got dict without"),
])
@pytest.mark.slow
def test_a_part_that_breaks_its_signature_gets_a_clear_error(capsys, pool, cache, part, message):
    code, out, err = run_command(capsys, *QUICK, "--part", part, "--order", part.split("=")[0], pool=pool,
                                 cache=cache)
    assert code == 2, (out, err)
    assert len(err) == 1 and message in err[0], err
    assert err[0].endswith(f"(user {part.split('=')[1]})")


@pytest.mark.parametrize("part, message", [
    ("returns=tests.user_parts:exiting_returns",
     "user code called sys.exit(0) during the run (user tests.user_parts:exiting_returns); a part must raise or "
     "return, not exit"),
    ("collector=tests.user_parts:NoneCollector", "part 'collector': "),
])
def test_a_part_that_exits_or_returns_nothing_is_a_failure_of_that_part(capsys, pool, cache, part, message):
    code, out, err = run_command(capsys, *QUICK, "--part", part, "--order", part.split("=")[0], pool=pool,
                                 cache=cache)
    assert code == 2, (out, err)
    assert len(err) == 1 and message in err[0], err
    assert "Traceback" not in out + " ".join(err)


@pytest.mark.parametrize("part, message", [
    ("returns=tests.user_parts:interrupting_returns",
     "part 'returns': raised KeyboardInterrupt: stop right there (user tests.user_parts:interrupting_returns)"),
    ("collector=tests.user_parts:InterruptingCollector",
     "user code raised KeyboardInterrupt during the run (user tests.user_parts:InterruptingCollector); a part must "
     "return, or raise an Exception"),
])
@pytest.mark.slow
def test_a_part_that_raises_keyboard_interrupt_itself_is_a_failure_of_that_part(capsys, pool, cache, part,
                                                                                  message):
    """Not a stop by Ctrl-C: no signal came, so the part broke its signature, as with any other exception."""
    code, out, err = run_command(capsys, *QUICK, "--part", part, "--order", part.split("=")[0], pool=pool,
                                 cache=cache)
    assert code == 2, (out, err)
    assert err == [f"python -m experiments.bisect: error: {message}"]


def test_an_honest_user_part_passes(capsys, pool, cache):
    code, out, err = run_command(capsys, *QUICK, "--part", "returns=tests.user_parts:float64_returns",
                                 "--order", "returns", pool=pool, cache=cache)
    assert code == 0, err
    assert "user tests.user_parts:float64_returns" in out and "verdict: all parts pass." in out


def test_without_checks_a_broken_part_goes_unnamed(capsys, pool, cache):
    code, out, err = run_command(capsys, *QUICK, "--order", "collector", "--no-checks",
                                 "--part", "collector=tests.user_parts:WrongShapeCollector", pool=pool, cache=cache)
    assert code == 2, (out, err)
    assert len(err) == 1
    assert "collect()[0].obs" not in err[0]  # the check that names the collector did not run in the worker
    assert "checks are off: without --no-checks the part at fault is named" in err[0]


def test_a_reference_that_cannot_pass_stops_the_bisect_with_exit_3(capsys, pool, cache):
    code, out, err = run_command(capsys, "--seeds", "0", "--epochs", "5", "--goal", "1000", "--batch-size", "200",
                                 "--num-envs", "4", pool=pool, cache=cache)
    assert code == 3, err
    assert "verdict: the reference alone fails the criterion" in out
    assert "not the parts: nothing else was run" in out
    assert "+ placeholders" not in out


@pytest.mark.parametrize("args, message", [
    (("--order", "policy,nope"), "unknown part(s) nope"),
    (("--order", "policy,policy"), "a part is listed twice"),
    (("--part", "collector"), "expected NAME=module:factory"),
    (("--part", "critic=mod:fn"), "unknown part 'critic'"),
    (("--part", "collector=no_such_module_xyz:C"), "cannot import module 'no_such_module_xyz'"),
    (("--part", "collector=tests.envs:NoSuchThing"), "module 'tests.envs' has no attribute 'NoSuchThing'"),
    (("--part", "collector=tests.envs:MAX_LENGTH"), "is not callable (it is a int value)"),
    (("--inject", "typo"), "unknown bug 'typo'; choose one of next-obs"),
    (("--inject", "next-obs", "--part", "collector=tests.envs:CounterEnv"), "--inject next-obs breaks the collector"),
    (("--epochs", "3"), "invalid --epochs 3: must be >= 5"),
    (("--seeds", "0,0"), "expected distinct seeds"),
    (("--env", "CartPole-v9"), "unknown env id 'CartPole-v9'"),
    (("--env", "Pendulum-v1"), "is not supported by the bisect; its reference is the essay's categorical"),
    (("--workers", "0"), "invalid --workers 0"),
    (("--time-limit", "0"), "invalid --time-limit 0: must be > 0 and at most 1,000,000 seconds"),
    (("--time-limit", "-5"), "invalid --time-limit -5: must be > 0"),
    (("--time-limit", "1e7"), "invalid --time-limit 10000000: must be > 0 and at most 1,000,000 seconds"),
    (("--time-limit", "nan"), "invalid --time-limit nan"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, pool, args, message):
    """On the shared worker pool: a --part's module is imported in one of its workers (a pool of the command's
    own is started, and a bad module refused there, in tests/failures/test_bad_input.py)."""
    code, out, err = run_command(capsys, *args, pool=pool)
    assert code == 2, err
    assert len(err) == 1 and "Traceback" not in err[0]
    assert message in err[0]


def test_bad_input_through_the_real_command_line():
    out = run_module("experiments.bisect", "--order", "policy,nope")
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "python -m experiments.bisect: error: argument --order: unknown part(s) nope; parts: placeholders, policy, "
        "loss, optimizer, collector, returns, batching (see --help)"]


# --- the essay's procedure, for real (slow) ---------------------------------------------------------------

def run_bisect(pool, cache, order, one_at_a_time, inject=None):
    plan = plan_checks(order, candidate_sources({}, inject), one_at_a_time)
    stream = io.StringIO()
    code, results = engine.bisect(plan, flags.default_settings(), SEEDS, pool=pool, one_at_a_time=one_at_a_time,
                                  stream=stream, cache=cache, time_limit=limits.DEFAULT_TIME_LIMIT)
    return code, results, stream.getvalue()


@pytest.mark.slow
def test_the_default_bisect_on_the_projects_parts_passes(pool, cache):
    code, results, text = run_bisect(pool, cache, PART_NAMES, one_at_a_time=False)
    assert [r.passed for r in results] == [True] * 8, text
    assert code == 0 and "verdict: all parts pass." in text
    # Under the default --time-limit, with room to spare: the slowest run took a small part of it.
    slowest = max(run.seconds for check in results for run in check.results)
    assert slowest < limits.DEFAULT_TIME_LIMIT / 10, slowest


@pytest.mark.slow
@pytest.mark.parametrize("bug", sorted(BUGS))
def test_cumulative_bisect_names_the_part_holding_the_bug(pool, cache, bug):
    part = BUGS[bug].part
    code, results, text = run_bisect(pool, cache, PART_NAMES, one_at_a_time=False, inject=bug)
    assert code == 1, text
    # the honest parts before it pass, and the check fails exactly when the broken part goes in
    assert [r.passed for r in results] == [True] * (PART_NAMES.index(part) + 1) + [False], text
    assert results[-1].check.inserted == (part,)
    assert f"verdict: suspect: {part} " in text


@pytest.mark.slow
@pytest.mark.parametrize("bug", sorted(BUGS))
def test_one_at_a_time_names_only_the_part_holding_the_bug(pool, cache, bug):
    part = BUGS[bug].part
    order = (part,) + tuple(p for p in ("placeholders", "optimizer") if p != part)
    code, results, text = run_bisect(pool, cache, order, one_at_a_time=True, inject=bug)
    assert code == 1, text
    failing = [r.check.inserted[0] for r in results[1:] if not r.passed]
    assert results[0].passed and failing == [part], text
    assert f"verdict: suspect: {part} (fails alone in the reference)" in text
