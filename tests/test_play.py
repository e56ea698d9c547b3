"""``python -m experiments.play`` on a run folder written by the real training CLI."""
import re

import numpy as np
import pytest

from tests.helpers import run_module

ROW = re.compile(r"^\s+(\d+)\s+(-?\d+\.\d)\s+(\d+)$")


def table(stdout):
    """[(episode, return, length)] from the printed per-episode table."""
    return [(int(m[1]), float(m[2]), int(m[3])) for m in map(ROW.match, stdout.splitlines()) if m]


def test_play_prints_a_table_and_records_one_frame_per_state(finished_run, tmp_path):
    out = tmp_path / "play.gif"
    result = run_module("experiments.play", str(finished_run), "--episodes", "3", "--seed", "4", "--record",
                        str(out))
    assert result.returncode == 0, result.stderr
    rows = table(result.stdout)
    assert [episode for episode, _, _ in rows] == [1, 2, 3]
    returns = np.array([ret for _, ret, _ in rows])
    lengths = [length for _, _, length in rows]
    assert list(returns) == lengths  # CartPole pays 1 per step
    assert f"3 episode(s): return {returns.mean():.1f} ± {returns.std():.1f}" in result.stdout
    import imageio.v3 as iio
    frames = iio.imread(out)
    # Each episode shows s_0 .. s_L: its reset state and the state after every step.
    assert frames.shape[0] == sum(length + 1 for length in lengths)
    assert f"recorded {frames.shape[0]} frames" in result.stdout
    assert frames.ndim == 4 and frames.shape[-1] == 3 and frames.std() > 0


def test_deterministic_play_takes_the_mode_and_the_seed_decides_sampling(finished_run, capsys):
    from experiments import play

    def returns(*flags):
        assert play.main([str(finished_run), "--checkpoint", "last", "--episodes", "4", *flags]) == 0
        return [ret for _, ret, _ in table(capsys.readouterr().out)]

    # The same seed gives the same episodes, sampled or not; another seed samples other actions.
    assert returns("--deterministic", "--seed", "1") == returns("--deterministic", "--seed", "1")
    assert returns("--seed", "1") == returns("--seed", "1")
    assert returns("--seed", "1") != returns("--seed", "2")


def test_the_most_probable_action_is_played(finished_run, monkeypatch):
    """--deterministic goes through act_deterministic (the mode) and never samples."""
    from agents import ReinforceAgent
    from experiments import play

    calls = {"mode": 0}
    real = ReinforceAgent.act_deterministic

    def counting(self, obs):
        calls["mode"] += 1
        return real(self, obs)

    monkeypatch.setattr(ReinforceAgent, "act_deterministic", counting)
    monkeypatch.setattr(ReinforceAgent, "act", lambda self, obs: pytest.fail("sampled under --deterministic"))
    assert play.main([str(finished_run), "--episodes", "2", "--deterministic"]) == 0
    assert calls["mode"] > 0


def test_rendering_a_mujoco_env_is_refused_in_one_line():
    """MuJoCo's renderer segfaults next to TensorFlow; play refuses before it renders anything."""
    import pytest

    from blocs.errors import UsageError
    from experiments.play import make_play_env

    with pytest.raises(UsageError, match="rendering MuJoCo envs is not supported yet"):
        make_play_env("InvertedPendulum-v5", "rgb_array")


def test_play_runs_a_box_action_run(tmp_path):
    """Continuous actions reach the env clipped; play prints its table for them too."""
    from tests.helpers import run_module

    trained = run_module("experiments.train", "--env", "tests.envs:BoxEcho-v0", "--epochs", "1",
                         "--batch-size", "50", "--num-envs", "2", "--logdir", str(tmp_path), "--run-name", "box")
    assert trained.returncode == 0, trained.stderr
    played = run_module("experiments.play", str(tmp_path / "essay-cartpole" / "box"), "--episodes", "2")
    assert played.returncode == 0, played.stderr
    assert "2 episode(s): return" in played.stdout
