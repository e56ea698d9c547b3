"""The probe ladder (``python -m experiments.doctor --probe``): every rung passes for the project's own
configuration and parts on several seeds, and each broken part the corpus and the injected bugs hold fails the
rung that isolates it, the report naming the capability, the parts and the bisect command. The goals and
budgets these tests hold the ladder to were measured on seeds 0-9 (docs/doctor.md, "The probe ladder")."""
import pytest

from experiments.doctor_lab import probes
from tests import doctor_corpus, doctor_probes
from tests.helpers import run_cli

SEEDS = (0, 1, 2)
FAILS_AT = {"loss-sign": "one-action", "stale-policy": "one-action", "next-obs": "observation",
            "rtg-off-by-one": "delayed-reward", "ragged-batch": "unequal-lengths", "mask-ignored": "unequal-lengths"}
"""Each injected bug and the first rung it fails."""
CORPUS_FAILS_AT = {"loss-sign": "one-action", "batch-averaged": "one-action", "broadcast": "one-action",
                   "shuffled": "one-action", "next-obs": "observation", "own-reward": "delayed-reward",
                   "mask-ignored": "unequal-lengths"}
"""Each corpus set-up whose fault a probe isolates, patched into the Trainer, and the first rung it fails
(front-padded, the weights right-aligned, passes every rung: docs/doctor.md says so with its numbers)."""


def failed_rung(outcomes):
    failed = [o.probe.name for o in outcomes if not o.passed]
    return failed[0] if failed else None


@pytest.mark.slow
def test_the_project_configuration_and_parts_pass_every_rung_on_several_seeds():
    config = doctor_probes.project_config()
    outcomes = probes.ladder(config, SEEDS)
    assert [o.probe.name for o in outcomes] == [p.name for p in probes.LADDER for _ in SEEDS]
    assert all(o.passed for o in outcomes), [(o.probe.name, o.best) for o in outcomes if not o.passed]
    outcomes = probes.ladder(config, SEEDS, parts=doctor_probes.project_parts())
    assert all(o.passed for o in outcomes) and len(outcomes) == 5 * len(SEEDS)


@pytest.mark.slow
@pytest.mark.parametrize("bug", sorted(FAILS_AT))
def test_each_injected_bug_fails_the_rung_that_isolates_it(bug):
    outcomes = probes.ladder(doctor_probes.project_config(), (0,), parts=doctor_probes.bug_parts(bug))
    assert failed_rung(outcomes) == FAILS_AT[bug], [(o.probe.name, o.best) for o in outcomes]


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CORPUS_FAILS_AT))
def test_each_corpus_fault_a_probe_isolates_fails_its_rung(case):
    fault = doctor_corpus.BY_NAME[case]
    config = doctor_probes.project_config().replace(**fault.changes)  # next-obs patches the plain collector
    with fault.patch():
        outcomes = probes.ladder(config, (0,))
    assert failed_rung(outcomes) == CORPUS_FAILS_AT[case], [(o.probe.name, o.best) for o in outcomes]


@pytest.mark.slow
def test_a_user_part_given_as_bisect_takes_it_is_named_with_its_bisect_command():
    result = run_cli("experiments.doctor", "--probe", "--seeds", "0",
                     "--part", "collector=tests.exercise_solutions:CollectorNextObs")
    assert result.returncode == 1, result.stdout + result.stderr
    out = result.stdout
    assert "failed: observation: observations aligned with their actions" in out
    assert "implicates: collector, batching, placeholders, policy" in out
    assert ("do: localise it: python -m experiments.bisect --env experiments.doctor_lab.probe_envs:ProbeObsAction-v0"
            in out)
    assert "--order collector,batching,placeholders,policy --part collector=tests.exercise_solutions:CollectorNextObs" \
        in out
