"""The doctor on hand-written run folders: each rule on the records that should fire it and on healthy ones
that must not, the report, --json, --write, sweep folders and every bad input (one line, exit 2, nothing
written). Written records keep these fast; tests/commands/test_doctor_corpus.py diagnoses real broken runs."""
import json
import math
import os

import numpy as np
import pytest

from blocs.config import Config
from experiments.doctor_lab import rules
from experiments.doctor_lab.random_policy import RandomReturn
from experiments.doctor_lab.records import read_records
from tests.helpers import assert_usage_error, run_cli, snapshot
from tests.doctor_records import healthy_curve, write_run

RANDOM = RandomReturn(22.0, 12.0, 20)
"""CartPole-v0's random policy, as the doctor measures it (21-23 over seeds)."""


def findings_of(folder):
    return [f.id for f in rules.diagnose(rules.Facts.of(read_records(str(folder)), RANDOM))]


def test_healthy_records_have_no_finding(tmp_path):
    assert findings_of(write_run(tmp_path / "run", *healthy_curve())) == []


@pytest.mark.parametrize("name", ["not-learning", "learning-rate-too-high", "learning-rate-too-low",
                                  "collapse-after-learning", "exploding-gradients", "no-gradient", "numerics",
                                  "baseline-not-fitting", "reward-scale", "slow-but-learning",
                                  "deterministic-too-early"])
def test_each_rule_finds_its_cause_first(tmp_path, name):
    returns, entropy, grads = healthy_curve()
    epochs = np.arange(30)
    extra, kwargs = None, {}
    if name == "not-learning":
        returns = 22 + np.sin(epochs)  # random's level; the entropy moves
        entropy = 0.693 - 0.01 * epochs
    elif name == "learning-rate-too-high":
        returns = np.full(30, 15.0)
        entropy = np.r_[0.693, 0.2, 0.05, 0.01, np.full(26, 0.0)]
    elif name == "learning-rate-too-low":
        returns, entropy = np.full(30, 22.5), np.full(30, 0.693)
    elif name in ("collapse-after-learning", "exploding-gradients"):
        returns = np.r_[np.minimum(22 + 15 * epochs[:18], 200), np.full(12, 40.0)]
        if name == "exploding-gradients":
            grads = grads.copy()
            grads[18] = 100.0
    elif name == "no-gradient":
        returns, entropy, grads = np.full(30, 22.0), np.full(30, 0.693), np.full(30, 1e-17)
    elif name == "numerics":
        kwargs = {"status": "failed", "reason": "NumericsError: epoch 30: NaN or Inf in loss/pseudo_loss"}
    elif name in ("baseline-not-fitting", "reward-scale"):
        extra = {"explained_variance": np.zeros(30)}
        kwargs = {"baseline": "value"}
        if name == "reward-scale":
            returns = returns * 1000
    elif name == "slow-but-learning":
        returns = 22 + 3 * epochs
        kwargs = {"epochs": 40}
    elif name == "deterministic-too-early":
        returns, entropy = _stuck_deterministic()
    found = findings_of(write_run(tmp_path / "run", returns, entropy, grads, extra, **kwargs))
    assert found and found[0] == name, found


def _stuck_deterministic():
    """fast-cartpole's stall at lr x5: up to about 60, then 45, the entropy 13% lost by epoch 3 and then
    (nearly) 0."""
    epochs = np.arange(30)
    return np.r_[np.linspace(22, 60, 20), np.full(10, 45.0)], np.maximum(0.693 - 0.03 * epochs, 0.005)


def test_deterministic_too_early_only_far_below_the_target(tmp_path):
    returns, entropy = _stuck_deterministic()
    stuck = rules.Facts.of(read_records(str(write_run(tmp_path / "stuck", returns, entropy, np.ones(30)))), RANDOM)
    top = rules.diagnose(stuck)[0]
    assert top.id == "deterministic-too-early" and top.severity == "error"
    assert "(0.7% of it, under 5%)" in top.evidence and "--lr 0.002 (it is 0.01)" in top.suggestion
    assert math.isclose(top.evidence_numbers["entropy_left"], 0.005 / 0.693)
    solved = write_run(tmp_path / "solved", np.minimum(22 + 8 * np.arange(30), 200.0), entropy, np.ones(30))
    assert findings_of(solved) == []  # deterministic at the target: done, not stuck
    rising = write_run(tmp_path / "rising", np.r_[returns[:20], np.linspace(45, 60, 10)], entropy, np.ones(30),
                       epochs=100)
    assert findings_of(rising) == ["deterministic-too-early"]  # it hides slow-but-learning: more epochs won't do
    never = write_run(tmp_path / "never", np.full(30, 10.0), entropy, np.ones(30))
    assert findings_of(never) == ["not-learning"]  # a run that never learned is not-learning's, for the bisect


def test_a_solved_run_whose_batches_leave_nothing_to_learn_has_no_gradient_finding(tmp_path):
    """Once every episode of a batch lasts 200 steps, the mean baseline leaves weights of 0 and the gradient is
    0 (fast-cartpole's runs: most of their epochs): those epochs say nothing about a broken gradient."""
    epochs = np.arange(30)
    returns = np.minimum(22 + 30 * epochs, 200.0)
    solved = returns == 200.0
    grads, spread = np.where(solved, 0.0, 1.5), np.where(solved, 0.0, 20.0)
    run = write_run(tmp_path / "run", returns, 0.693 - 0.004 * epochs, grads, {"return_std": spread},
                    baseline="mean")
    assert findings_of(run) == []
    broken = write_run(tmp_path / "broken", np.full(30, 22.0), np.full(30, 0.693), np.where(solved, 0.0, 1e-17),
                       {"return_std": np.where(solved, 0.0, 12.0)})
    assert findings_of(broken)[0] == "no-gradient"


def test_a_fitting_value_baseline_and_large_rewards_alone_are_no_finding(tmp_path):
    returns, entropy, grads = healthy_curve()
    fit = write_run(tmp_path / "fit", returns, entropy, grads, {"explained_variance": np.full(30, 0.5)},
                    baseline="value")
    large = write_run(tmp_path / "large", returns * 1e4, entropy, grads * 1e4)
    assert findings_of(fit) == [] and findings_of(large) == []


def test_too_early_to_tell_is_no_finding(tmp_path):
    assert findings_of(write_run(tmp_path / "run", np.full(5, 22.0), np.full(5, 0.69), np.ones(5), epochs=50)) == []


def test_command_report_json_and_nothing_written(tmp_path):
    run = write_run(tmp_path / "run", np.full(30, 22.5), np.full(30, 0.693), np.ones(30), lr=1e-4)
    before = snapshot(run)
    out = tmp_path / "findings.json"
    result = run_cli("experiments.doctor", run, "--json", out)
    assert result.returncode == 1, result.stderr
    assert "learning-rate-too-low" in result.stdout and "evidence: entropy within" in result.stdout
    assert "--lr 0.001 (it is 0.0001)" in result.stdout
    data = json.loads(out.read_text())
    finding = data["runs"][0]["findings"][0]
    assert finding["id"] == "learning-rate-too-low" and finding["severity"] == "error"
    assert finding["evidence_numbers"]["lr"] == 1e-4 and math.isclose(finding["evidence_numbers"]["best"], 22.5)
    assert snapshot(run) == before


def test_healthy_run_says_why(tmp_path):
    result = run_cli("experiments.doctor", write_run(tmp_path / "run", *healthy_curve()))
    assert result.returncode == 0, result.stderr
    assert "no finding: it looks healthy" in result.stdout and "reached at epoch" in result.stdout


def test_write_puts_the_report_in_the_run(tmp_path):
    run = write_run(tmp_path / "run", np.full(30, 22.5), np.full(30, 0.693), np.ones(30), lr=1e-4)
    result = run_cli("experiments.doctor", run, "--write")
    assert result.returncode == 1, result.stderr
    assert "learning-rate-too-low" in (run / "doctor.md").read_text()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = [name for name in os.listdir(run) if name.endswith(".doctor")]
    accumulator = EventAccumulator(str(run / events[0]))
    accumulator.Reload()
    assert accumulator.Tags()["tensors"] == ["doctor/report"]
    assert b"learning-rate-too-low" in accumulator.Tensors("doctor/report")[0].tensor_proto.string_val[0]


def test_sweep_folder_one_verdict_per_run_and_a_summary(tmp_path):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "sweep.json").write_text(json.dumps({"base_config": {}, "seeds": [0, 1, 2], "grid": {}}))
    for seed in (0, 2):
        write_run(sweep / "base" / f"seed-{seed}", *healthy_curve())
    collapsing = np.r_[np.minimum(22 + 15 * np.arange(18), 200), np.full(12, 40.0)]
    write_run(sweep / "base" / "seed-1", collapsing, healthy_curve()[1], np.ones(30))
    result = run_cli("experiments.doctor", sweep)
    assert result.returncode == 1, result.stderr
    assert "base/seed-1: collapse-after-learning" in result.stdout
    assert "summary: base/seed-1: collapse-after-learning; the others are healthy" in result.stdout


def test_a_run_still_training_is_read_as_far_as_it_goes(tmp_path):
    run = write_run(tmp_path / "run", *healthy_curve(), status="running", epochs=100)
    with open(run / "progress.csv", "a") as f:
        f.write("30,31000,10,2")  # the row being written
    result = run_cli("experiments.doctor", run)
    assert result.returncode == 0, result.stderr
    assert "30 of 100 epoch(s), still training" in result.stdout


def _bad(tmp_path, kind):
    run = write_run(tmp_path / "run", *healthy_curve())
    if kind == "not a run":
        os.remove(run / "config.json")
    elif kind == "empty":
        (run / "progress.csv").write_text("")
    elif kind == "damaged":
        (run / "progress.csv").write_text("epoch,env_steps\n0,x,1\n")
    elif kind == "one epoch":
        write_run(run, np.full(1, 22.0), np.full(1, 0.69), np.ones(1))
    elif kind == "sweep mid-write":
        run = tmp_path / "sweep"
        (run / "base").mkdir(parents=True)
        (run / "sweep.json").write_text('{"base_config": {')
    return run


@pytest.mark.parametrize("kind, message", [
    ("not a run", "is not a run folder (it has no config.json)"),
    ("empty", "progress.csv is empty"),
    ("damaged", "is not a progress.csv header"),
    ("one epoch", "has 1 epoch(s); the doctor needs at least 2"),
    ("sweep mid-write", "cannot read"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, kind, message):
    folder = _bad(tmp_path, kind)
    before = snapshot(tmp_path)
    result = run_cli("experiments.doctor", folder, "--json", tmp_path / "out.json", "--write")
    assert_usage_error(result, message)
    assert snapshot(tmp_path) == before


# --- the probe ladder ---------------------------------------------------------------------------------------
def _episode(env_name, actions, seed=0):
    import gymnasium as gym

    from experiments.doctor_lab import probe_envs

    env = gym.make(probe_envs.env_id(env_name))
    obs, _ = env.reset(seed=seed)
    seen, rewards = [float(obs[0])], []
    for action in actions:
        obs, reward, terminated, truncated, _ = env.step(action)
        seen.append(float(obs[0]))
        rewards.append(reward)
        if terminated or truncated:
            break
    env.close()
    return seen, rewards


def test_probe_envs_pay_what_they_isolate():
    assert _episode("ProbeOneAction-v0", [1])[1] == [1.0] and _episode("ProbeOneAction-v0", [0])[1] == [0.0]
    for seed in range(4):
        seen, _ = _episode("ProbeObsAction-v0", [0], seed)
        right = int(seen[0] > 0)
        assert _episode("ProbeObsAction-v0", [right], seed) == ([seen[0], 0.0], [1.0])  # s_{t+1} carries nothing
        assert _episode("ProbeObsAction-v0", [1 - right], seed)[1] == [0.0]
        cue = _episode("ProbeDelayed-v0", [0], seed)[0][0]
        seen, rewards = _episode("ProbeDelayed-v0", [int(cue > 0)] + [0] * 9, seed)
        assert rewards == [0.0] * 4 + [1.0] and seen[1:] == [0.0] * 5  # paid at the end, the cue shown once
        assert _episode("ProbeDelayed-v0", [int(cue < 0)] + [1] * 9, seed)[1] == [0.0] * 5
    lengths = set()
    for seed in range(20):  # action 0 is right while the cue is 1; the first wrong one ends it, or step 8
        seen, rewards = _episode("ProbeSurvive-v0", [0] * 10, seed)
        cues = seen[:len(rewards)]
        assert all(c == 1 for c in cues[:-1]) and (cues[-1] == 0 or len(rewards) == 8) and set(rewards) == {1.0}
        assert seen[-1] == 0.5  # no cue after the last step
        lengths.add(len(rewards))
    assert len(lengths) >= 3  # episodes of unequal length
    _, rewards = _episode("ProbeSurvive1e3-v0", [0] * 10, 3)
    assert set(rewards) == {1e3}


def test_a_probe_that_fails_names_its_capability_parts_and_bisect_command():
    from experiments import bisect

    result = run_cli("experiments.doctor", "--probe", "--inject", "loss-sign", "--seeds", "0")
    assert result.returncode == 1, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    assert lines[-4] == "failed: one-action: the sign of the loss and the log-probability of the action taken"
    assert "goal is 0.9, a random policy gets 0.5" in lines[-3]
    assert lines[-2] == "  implicates: loss, policy, optimizer, returns"
    words = lines[-1].split("do: localise it: ", 1)[1].split()
    assert words[:3] == ["python", "-m", "experiments.bisect"] and words[-2:] == ["--inject", "loss-sign"]
    args = bisect.build_parser().parse_args(words[3:])  # a command that exists, with flags it takes
    assert (args.env_id, args.goal, args.order[0]) == ("experiments.doctor_lab.probe_envs:ProbeOneAction-v0", 0.9,
                                                       "loss")


@pytest.mark.parametrize("args, message", [
    (["--probe", "--part", "loss=tests.exercise_solutions:loss", "--baseline", "mean"], "drop --baseline"),
    (["--probe", "--inject", "no-such-bug"], "unknown bug 'no-such-bug'"),
    (["--probe", "--inject", "loss-sign", "--part", "loss=tests.exercise_solutions:loss"], "which --part replaces"),
    (["--probe", "--write"], "the probe ladder writes only --json"),
    (["--probe", "--seeds", "1,1"], "--seeds: expected distinct seeds"),
    (["--probe", "--env", "NoSuchEnv-v0"], "unknown env id 'NoSuchEnv-v0'"),
    ([], "pass RUN_DIR"),
])
def test_probe_bad_input_is_one_line(args, message):
    assert_usage_error(run_cli("experiments.doctor", *args), message)


def test_probe_flags_without_probe_are_refused(tmp_path):
    run = write_run(tmp_path / "run", *healthy_curve())
    assert_usage_error(run_cli("experiments.doctor", run, "--lr", "0.1"), "--lr only with --probe")


def test_signal_to_noise_on_hand_made_gradients():
    from experiments.doctor_lab.gradient_noise import signal_to_noise

    # mean (2, 1): |mean|^2 = 5; per-component variances (ddof 1) 2 and 2: trace 4; 5 - 4 / 2 = 3; 3 / 4
    two = signal_to_noise([[1.0, 0.0], [3.0, 2.0]])
    assert (two.signal, two.noise, two.ratio, two.batches) == (3.0, 4.0, 0.75, 2)
    # opposite gradients: mean 0, trace 4 - the mean's own noise taken off leaves -2: no signal detected
    opposite = signal_to_noise([[1.0, 1.0], [-1.0, -1.0]])
    assert (opposite.signal, opposite.noise, opposite.ratio) == (-2.0, 4.0, -0.5)
    # four batches (1, 2, 3, 6) of one parameter: mean 3, variance 14 / 3; 9 - (14 / 3) / 4 = 47 / 6
    four = signal_to_noise([[1.0], [2.0], [3.0], [6.0]])
    assert math.isclose(four.noise, 14 / 3) and math.isclose(four.signal, 47 / 6)
    assert math.isclose(four.ratio, (47 / 6) / (14 / 3))
    with pytest.raises(ValueError):
        signal_to_noise([[1.0, 2.0]])


def test_the_run_s_own_estimator_is_measured():
    from experiments.doctor_lab.gradient_noise import estimator_name

    assert estimator_name(Config()) == "rtg"
    assert estimator_name(Config(reward_to_go=False)) == "full"
    assert estimator_name(Config(reward_to_go=False, baseline="mean", baseline_leave_one_out=True)) == "full+mean-loo"
    assert estimator_name(Config(baseline="value")) == "rtg+value"


def _measurement(ratio, estimator="full"):
    from experiments.doctor_lab.gradient_noise import Measurement, Ratio

    return Measurement(estimator, Ratio(ratio * 100.0, 100.0, ratio, 16), Ratio(0.4 * 100, 100.0, 0.4, 16), 500,
                       540.0, 9.4, 30, 90.0, 2.0)


def _stalled_run(tmp_path, **changes):
    returns = np.r_[np.linspace(22, 80, 20), np.full(10, 80.0)] + np.sin(np.arange(30))  # up, then flat at 80
    return write_run(tmp_path / "run", returns, 0.693 - 0.003 * np.arange(30), np.full(30, 1.5), epochs=30,
                     **changes)


def test_high_variance_gradient_fires_below_its_threshold_with_the_flags_to_try(tmp_path):
    facts = rules.Facts.of(read_records(str(_stalled_run(tmp_path, reward_to_go=False))), RANDOM)
    asked = []
    found = rules.diagnose(facts, lambda records: asked.append(records) or _measurement(rules.LOW_SIGNAL / 2))
    assert len(asked) == 1 and [f.id for f in found][:1] == ["high-variance-gradient"]
    top = found[0]
    assert "signal-to-noise 0.025" in top.evidence and "16 batches" in top.evidence and "full" in top.evidence
    assert "--batch-size 10000 (it is 1000;" in top.suggestion and "--reward-to-go" in top.suggestion
    assert "--baseline mean" in top.suggestion and top.evidence_numbers["signal_to_noise"] == rules.LOW_SIGNAL / 2
    healthy = rules.diagnose(facts, lambda records: _measurement(rules.LOW_SIGNAL * 3))
    assert "high-variance-gradient" not in [f.id for f in healthy]
    assert "high-variance-gradient" not in [f.id for f in rules.diagnose(facts, lambda records: None)]


def test_high_variance_gradient_is_measured_only_for_a_run_stalled_without_another_cause(tmp_path):
    def never(records):
        raise AssertionError("measured")

    for name, (returns, entropy) in {"reached": healthy_curve()[:2],
                                     "not-learning": (22 + np.sin(np.arange(30)), 0.693 - 0.01 * np.arange(30)),
                                     "lr-too-low": (np.full(30, 22.5), np.full(30, 0.693))}.items():
        facts = rules.Facts.of(read_records(str(write_run(tmp_path / name, returns, entropy, np.ones(30)))), RANDOM)
        rules.diagnose(facts, never)


def test_a_stalled_run_without_a_checkpoint_is_not_measured(tmp_path):
    from experiments.doctor_lab import gradient_noise

    records = read_records(str(_stalled_run(tmp_path)))
    assert gradient_noise.of_records(records) is None
