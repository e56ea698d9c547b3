"""The benchmark in a tiny configuration: it runs and writes valid JSON with every field (no timing checks)."""
import json

import pytest

from tests.helpers import assert_run_failed, assert_usage_error, run_cli, run_module


@pytest.mark.slow  # a whole-tool run: 28 measurements, each with its own agent and graph
def test_tiny_benchmark_writes_every_field(tmp_path):
    out = tmp_path / "bench.json"
    result = run_cli("experiments.benchmark", "--epochs", "1", "--batch-size", "300", "--num-envs", "1,4",
                     "--single-step-epochs", "1", "--scaling", "300,600", "--full-run-epochs", "2",
                     "--repeats", "2", "--json", str(out))
    assert result.returncode == 0, result.stderr
    data = json.loads(out.read_text())
    assert [e["num_envs"] for e in data["per_num_envs"]] == [1, 4]
    assert data["repeats"] == 2 and data["single_step"]["repeats"] == 2
    for entry in data["per_num_envs"]:
        for part in ("random", "acting", "collect", "train"):
            assert entry[part]["steps_per_second"] > 0 and entry[part]["repeats"] == 2, part
        assert entry["train"]["env_steps"] >= 300
        assert set(entry["train"]["breakdown_seconds"]) == {"sampling", "weights", "update", "logging", "other"}
        assert entry["ratio_train_acting"] > 0 and entry["ratio_train_random"] > 0
    assert data["single_step"]["env_steps"] >= 300
    assert data["single_step_default_session"]["env_steps"] >= 300
    assert data["best"]["num_envs"] in (1, 4) and data["best"]["ratio_train_single_step"] > 0
    assert [(s["num_envs"], s["batch_size"]) for s in data["scaling"]] == [(1, 300), (1, 600), (4, 300), (4, 600)]
    for first in (data["scaling"][0], data["scaling"][2]):
        assert first["relative_cost_per_step"] == 1.0 and first["relative_cost_per_step_taken"] == 1.0
    for s in data["scaling"]:  # every sub-env step taken is a batch step or an idle one
        assert s["us_per_step_taken"] * (s["env_steps"] + s["idle_steps"]) == \
            pytest.approx(s["us_per_step"] * s["env_steps"])
    best = next(e for e in data["per_num_envs"] if e["num_envs"] == data["best"]["num_envs"])
    taken = best["train"]["env_steps"] + best["train"]["idle_steps"]
    assert data["best"]["idle_share"] == pytest.approx(best["train"]["idle_steps"] / taken)
    assert data["best"]["ratio_train_acting_steps_taken"] == \
        pytest.approx(data["best"]["ratio_train_acting"] / (1 - data["best"]["idle_share"]))
    assert data["full_run"]["epochs"] == 2
    assert data["peak_rss_mb"] > 0
    for heading in ("(a) random", "(a') acting", "(c) train", "(d) one sess.run", "scaling", "peak memory"):
        assert heading in result.stdout


def test_bad_benchmark_input_is_one_line(tmp_path):
    for args, message in ((("--num-envs", "0"), "--num-envs"), (("--json", str(tmp_path / "no" / "x.json")),
                                                              "not writable"), (("--repeats", "0"), "--repeats 0")):
        result = run_module("experiments.benchmark", *args)
        assert result.returncode == 2
        assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1, result.stderr


def test_zero_single_step_epochs_is_refused_before_any_measurement():
    result = run_cli("experiments.benchmark", "--single-step-epochs", "0", "--num-envs", "2", "--repeats", "1")
    assert_usage_error(result, "invalid --single-step-epochs 0: must be >= 1")
    assert "measurement" not in result.stdout + result.stderr


@pytest.mark.slow
def test_a_user_baseline_that_breaks_its_promise_is_one_line_in_the_benchmark():
    result = run_cli("experiments.benchmark", "--baseline", "tests.user_baselines:short_weights", "--batch-size",
                     "100", "--hidden", "8", "--num-envs", "2", "--single-step-epochs", "1", "--full-run-epochs",
                     "0", "--scaling", "", "--repeats", "1")
    assert_run_failed(result, "python -m experiments.benchmark: error: baseline 'tests.user_baselines:short_weights': "
                              "weights() returned shape [")
    assert result.stderr.strip().splitlines()[-1].startswith(
        "python -m experiments.benchmark: error: baseline 'tests.user_baselines:short_weights': weights() returned "
        "shape [")


@pytest.mark.slow
def test_an_env_whose_episodes_never_end_is_one_line_in_the_benchmark():
    result = run_cli("experiments.benchmark", "--env", "tests.envs:NeverEnding-v0", "--batch-size", "50", "--hidden",
                     "8", "--num-envs", "2", "--epochs", "1", "--full-run-epochs", "0", "--scaling", "", "--repeats",
                     "1")
    assert_run_failed(result, "python -m experiments.benchmark: error: env 'NeverEnding-v0': an episode ran ")
    assert result.stderr.strip().splitlines()[-1].startswith(
        "python -m experiments.benchmark: error: env 'NeverEnding-v0': an episode ran ")


def test_the_one_step_at_a_time_loop_stops_an_episode_that_never_ends_at_the_cap():
    """(d) plays its episodes one step at a time: capped as the collector caps its trajectories."""
    import types

    import numpy as np

    import tests.envs  # noqa: F401
    from blocs.collector import EpisodeCap
    from blocs.envs import make_env
    from blocs.errors import UserCodeError
    from experiments.benchmark_lab.single_step import collect_batch

    class Session:  # one sess.run per step, as the loop makes them
        calls = 0

        def run(self, fetch, feed):
            self.calls += 1
            assert self.calls <= 20_000, "the episode went on past the cap"  # fails, never hangs
            return np.zeros(1, np.int64)

    env = make_env("NeverEnding-v0")
    obs, _ = env.reset(seed=0)
    graph = types.SimpleNamespace(sample="sample", obs="obs")
    with pytest.raises(UserCodeError, match=r"env 'NeverEnding-v0': an episode ran 10000 steps without ending"):
        collect_batch(Session(), graph, env, obs, 50, EpisodeCap.of("NeverEnding-v0", 50))
    env.close()


FAILING = ("--epochs", "10", "--batch-size", "100", "--hidden", "8", "--num-envs", "1", "--single-step-epochs", "1",
           "--full-run-epochs", "0", "--scaling", "", "--repeats", "1")
"""Measurements of 10 epochs of 100 steps on one sub-env: over 600 steps of it in (a) already."""
STOPPED = "; the benchmark stopped, nothing was written; "
USER_FIX = STOPPED + "fix it, then run the command again"


@pytest.mark.parametrize("args, message", [
    (("--env", "tests.envs:HugeReward-v0"), STOPPED +
     "the weights (the reward-to-go minus the baseline) overflow float32: scale the env's rewards down"),
    (("--env", "tests.envs:BrokenStepLater-v0"),  # in (a), the vector env stepping alone
     "env 'BrokenStepLater-v0': step() raised RuntimeError: the simulator crashed" + USER_FIX),
    (("--env", "tests.envs:BrokenResetLater-v0"),  # in (a), at the first autoreset
     "env 'BrokenResetLater-v0': reset() raised RuntimeError: reset failed" + USER_FIX),
    (("--baseline", "tests.user_baselines:raising_weights"),
     "baseline 'tests.user_baselines:raising_weights': weights() raised ValueError: median of nothing" + USER_FIX),
    (("--baseline", "tests.user_baselines:nan_weights_at_5"),
     "baseline 'tests.user_baselines:nan_weights_at_5': weights() returned NaN or Inf"),
    (("--baseline", "tests.user_baselines:zeroes_batch_rewards"),
     "weights() modified the batch or an array it was given in place"),
])
@pytest.mark.slow
def test_a_failure_during_the_measurements_is_one_line_exit_3_nothing_written(tmp_path, args, message):
    out = tmp_path / "bench.json"
    result = run_cli("experiments.benchmark", *FAILING, *args, "--json", str(out))
    assert_run_failed(result, message)
    assert "the benchmark stopped, nothing was written" in result.stderr
    assert not out.exists()


def test_a_nan_stop_in_the_benchmark_names_its_epoch_and_tensor():
    result = run_cli("experiments.benchmark", *FAILING, "--env", "tests.envs:HugeReward-v0")
    assert_run_failed(result, "python -m experiments.benchmark: error: epoch 0: NaN or Inf in weights (")


def test_a_baseline_failing_before_the_measurements_is_exit_2():
    result = run_cli("experiments.benchmark", *FAILING, "--baseline", "tests.user_baselines:raising_build")
    assert_usage_error(result, "baseline 'tests.user_baselines:raising_build': build() raised RuntimeError: no graph")
    assert "measurement" not in result.stdout + result.stderr


def test_the_one_step_at_a_time_loop_names_an_env_that_raises():
    import types

    import numpy as np

    import tests.envs  # noqa: F401
    from blocs.envs import make_env
    from blocs.errors import UserCodeError
    from experiments.benchmark_lab.single_step import collect_batch

    class Session:
        def run(self, fetch, feed):
            return np.zeros(1, np.int64)

    graph = types.SimpleNamespace(sample="sample", obs="obs")
    for env_id, message in (("BrokenStep-v0", r"env 'BrokenStep-v0': step\(\) raised RuntimeError: the simulator "
                                              r"crashed"),
                            ("BrokenResetLater-v0", r"env 'BrokenResetLater-v0': reset\(\) raised RuntimeError: "
                                                    r"reset failed")):
        env = make_env(env_id)
        obs, _ = env.reset(seed=0)
        with pytest.raises(UserCodeError, match=message):
            collect_batch(Session(), graph, env, obs, 50)
        env.close()
