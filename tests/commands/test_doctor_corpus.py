"""The doctor on its corpus of faults (tests/doctor_corpus.py): every set-up trained small with its fault
active, then diagnosed as the command does (the gradient's signal-to-noise measured where the records leave a
run stalled). The top finding must name the right cause for at least 90% of the broken set-ups, and
the healthy ones (and the odd ones that learn) must have no finding at all."""
import pytest

from experiments.doctor_lab import gradient_noise, random_policy, rules
from experiments.doctor_lab.records import read_records
from tests import doctor_corpus

RIGHT_TOP_FINDINGS = 0.9


@pytest.mark.slow
def test_corpus_rates(tmp_path):
    import tests.doctor_envs  # noqa: F401

    randoms, wrong, false_alarms = {}, [], []
    for case in doctor_corpus.CASES:
        run_dir = doctor_corpus.train(case, str(tmp_path))
        records = read_records(run_dir)
        env_id = records.config.env_id
        if env_id not in randoms:
            randoms[env_id] = random_policy.measure(env_id)
        found = [f.id for f in rules.diagnose(rules.Facts.of(records, randoms[env_id]), gradient_noise.of_records)]
        if case.expected is None and found:
            false_alarms.append((case.name, found))
        elif case.expected is not None and (not found or found[0] != case.expected):
            wrong.append((case.name, case.expected, found))
    broken = [case for case in doctor_corpus.CASES if case.expected is not None]
    assert len(broken) >= 20
    assert not false_alarms, false_alarms
    assert 1 - len(wrong) / len(broken) >= RIGHT_TOP_FINDINGS, wrong
