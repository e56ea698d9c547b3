"""``python -m experiments.play`` on a run folder written by the real training CLI."""
import re

import numpy as np
import pytest

from tests.helpers import assert_usage_error, made_once, run_cli, run_module

ROW = re.compile(r"^\s+(\d+)\s+(-?\d+\.\d)\s+(\d+)$")


def table(stdout):
    """[(episode, return, length)] from the printed per-episode table."""
    return [(int(m[1]), float(m[2]), int(m[3])) for m in map(ROW.match, stdout.splitlines()) if m]


def test_play_prints_a_table_and_records_one_frame_per_state(finished_run, tmp_path):
    out = tmp_path / "play.gif"
    result = run_cli("experiments.play", str(finished_run), "--episodes", "3", "--seed", "4", "--record",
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
    from agents.reinforce import ReinforceAgent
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


@pytest.fixture(scope="module")
def pendulum_run(tmp_path_factory):
    """A tiny InvertedPendulum-v5 (MuJoCo) run: one epoch of about 100 steps, so its episodes are short (made
    once for every test of the run: do not change it)."""
    def make(logdir):
        result = run_cli("experiments.train", "--config", "inverted-pendulum", "--epochs", "1", "--batch-size",
                         "100", "--num-envs", "2", "--hidden", "8", "--logdir", str(logdir), "--run-name", "ip")
        assert result.returncode == 0, result.stderr

    logdir, _ = made_once(tmp_path_factory, "pendulum-run", make)
    return logdir / "inverted-pendulum" / "ip"


def test_a_mujoco_env_is_recorded_and_plays_as_without_rendering(pendulum_run, tmp_path):
    """MuJoCo renders (EGL, headless) in play's env process, away from TensorFlow: no crash, the pendulum
    moves in the frames, and the episodes are those of the in-process env with the same seed."""
    import imageio.v3 as iio

    from experiments.play import CAPTION_HEIGHT

    out = tmp_path / "pendulum.gif"
    recorded = run_cli("experiments.play", str(pendulum_run), "--episodes", "1", "--seed", "3",
                       "--record", str(out))
    assert recorded.returncode == 0, recorded.stderr
    assert "Traceback" not in recorded.stderr
    rows = table(recorded.stdout)
    assert len(rows) == 1
    _, ret, length = rows[0]
    # InvertedPendulum-v5 pays 1 per step except the terminating one; a one-epoch policy soon drops it.
    assert 0 < length < 1000 and ret == length - 1
    assert f"1 episode(s): return {ret:.1f} ± 0.0, length {length:.1f} ± 0.0" in recorded.stdout
    frames = iio.imread(out)
    assert frames.shape[0] == length + 1
    assert f"recorded {length + 1} frames" in recorded.stdout
    scene = frames[:, CAPTION_HEIGHT:]  # below the caption strip, which changes every frame anyway
    assert scene.std() > 0 and np.abs(scene[0].astype(int) - scene[-1].astype(int)).max() > 0
    assert not [p.name for p in tmp_path.iterdir() if p.name != out.name]  # no temporary file left

    unrendered = run_cli("experiments.play", str(pendulum_run), "--episodes", "1", "--seed", "3")
    assert unrendered.returncode == 0, unrendered.stderr
    assert table(unrendered.stdout) == rows


@pytest.fixture(scope="module")
def probe_run(tmp_path_factory):
    """A run on tests.envs:TensorFlowProbe-v0, whose rewards tell whether TensorFlow is loaded next to it."""
    logdir = tmp_path_factory.mktemp("probe")
    result = run_cli("experiments.train", "--env", "tests.envs:TensorFlowProbe-v0", "--epochs", "1",
                     "--batch-size", "12", "--num-envs", "2", "--hidden", "8", "--logdir", str(logdir),
                     "--run-name", "probe")
    assert result.returncode == 0, result.stderr
    return logdir / "essay-cartpole@tests.envs-TensorFlowProbe-v0" / "probe"


@pytest.mark.slow
def test_the_rendering_env_process_never_loads_tensorflow(probe_run, tmp_path):
    """The probe pays +1 per step without TensorFlow in its process and -1 with it: recorded, the episodes
    are played in the env process (+3), unrendered next to the agent (-3). The recording is a real
    ``python -m`` process, which starts its env process before it loads TensorFlow itself; unrendered, play
    runs here, next to this process's TensorFlow, as it runs next to its own."""
    from tests.envs import TensorFlowProbeEnv

    recorded = run_module("experiments.play", str(probe_run), "--episodes", "2", "--record",
                          str(tmp_path / "probe.gif"))
    assert recorded.returncode == 0, recorded.stderr
    length = TensorFlowProbeEnv.LENGTH
    assert table(recorded.stdout) == [(1, float(length), length), (2, float(length), length)]
    unrendered = run_cli("experiments.play", str(probe_run), "--episodes", "2")
    assert unrendered.returncode == 0, unrendered.stderr
    assert table(unrendered.stdout) == [(1, -float(length), length), (2, -float(length), length)]


def test_the_env_process_is_spawned_not_forked():
    """Even from a process that has TensorFlow loaded, the env process starts without it."""
    from blocs.tf1 import tf  # noqa: F401  (loaded here, on purpose)
    from experiments.episodes.play_env import ChildProcessEnv

    env = ChildProcessEnv("tests.envs:TensorFlowProbe-v0", "rgb_array")
    try:
        obs, frame = env.reset(0)
        assert frame.shape == (16, 16, 3) and frame.max() == 0
        obs, reward, terminated, truncated, frame = env.step(1)
        assert reward == 1.0 and obs.tolist() == [1.0] and frame.max() == 40
        assert env.metadata["render_fps"] == 10 and env.action_space.n == 2
    finally:
        env.close()
    assert not env._process.is_alive()


def test_a_crash_of_the_env_process_is_one_usage_error():
    """A renderer that kills its process (as a segmentation fault would) gives a one-line error here, at the
    first frame: the one the child draws as it starts."""
    from blocs.errors import UsageError
    from experiments.episodes.play_env import ChildProcessEnv

    env = ChildProcessEnv("tests.envs:KilledOnRender-v0", "rgb_array")
    try:
        with pytest.raises(UsageError, match=r"rendering process ended while making the env and drawing its first "
                                             r"frame \(killed by SIGKILL\)") as caught:
            env.reset(0)
        assert "\n" not in str(caught.value)
    finally:
        env.close()
    assert not env._process.is_alive()


@pytest.fixture(scope="module")
def box_run(tmp_path_factory):
    """A run on tests.envs:BoxEcho-v0 (2-D Box actions, no render modes)."""
    logdir = tmp_path_factory.mktemp("box")
    trained = run_cli("experiments.train", "--env", "tests.envs:BoxEcho-v0", "--epochs", "1",
                      "--batch-size", "50", "--num-envs", "2", "--logdir", str(logdir), "--run-name", "box")
    assert trained.returncode == 0, trained.stderr
    return logdir / "essay-cartpole@tests.envs-BoxEcho-v0" / "box"


@pytest.mark.parametrize("case", ["no-rgb-array", "unknown-backend", "backend-fails-at-render"])
@pytest.mark.slow
def test_a_failure_in_the_env_process_is_one_line(case, request, tmp_path):
    """The env process cannot make its env, or its renderer fails: one line, exit 2, no traceback from
    either process, and nothing written."""
    import os

    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    if case == "no-rgb-array":
        run, expected = request.getfixturevalue("box_run"), "env 'BoxEcho-v0' cannot render 'rgb_array' " \
                                                             "(its render modes: none)"
    elif case == "unknown-backend":
        run, expected = request.getfixturevalue("pendulum_run"), "MUJOCO_GL='nonexistent' is not an OpenGL " \
                                                                 "backend MuJoCo knows; set MUJOCO_GL=egl"
        env["MUJOCO_GL"] = "nonexistent"
    else:  # MuJoCo imports with a placeholder context here, and fails when it makes its EGL context
        run, expected = request.getfixturevalue("pendulum_run"), "MuJoCo's OpenGL backend MUJOCO_GL=egl " \
                                                                 "failed (ImportError: Cannot use EGL"
        env.update(MUJOCO_GL="egl", PYOPENGL_PLATFORM="osmesa")
    out = tmp_path / "never.gif"
    result = run_module("experiments.play", str(run), "--episodes", "1", "--record", str(out), env=env)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert lines[0].startswith("python -m experiments.play: error: ") and expected in lines[0]
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_ctrl_c_ends_play_and_its_env_process(finished_run, tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) while recording: one line, exit
    130, no file, and no process of the command is left."""
    import os
    import signal
    import subprocess
    import sys
    import time
    import uuid

    from tests.helpers import ROOT

    mark = uuid.uuid4().hex
    env = dict(os.environ, PLAY_TEST_MARK=mark, PYTHONUNBUFFERED="1")
    out = tmp_path / "never.gif"
    proc = subprocess.Popen([sys.executable, "-m", "experiments.play", str(finished_run), "--episodes", "100000",
                             "--record", str(out)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert proc.stdout.readline().startswith("playing ")  # the env process is up and stepping
        time.sleep(1.0)
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines() == ["python -m experiments.play: interrupted; nothing recorded"]
    assert not list(tmp_path.iterdir())
    deadline = time.time() + 10
    while marked_processes(mark) and time.time() < deadline:
        time.sleep(0.1)
    assert not marked_processes(mark)


def marked_processes(mark: str) -> list[int]:
    """Pids of the processes whose environment holds PLAY_TEST_MARK=mark."""
    import os

    pids = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/environ", "rb") as f:
                    if f"PLAY_TEST_MARK={mark}".encode() in f.read().split(b"\0"):
                        pids.append(int(name))
            except OSError:
                pass
    return pids


def test_play_runs_a_box_action_run(box_run):
    """Continuous actions reach the env clipped; play prints its table for them too."""
    played = run_cli("experiments.play", str(box_run), "--episodes", "2")
    assert played.returncode == 0, played.stderr
    assert "2 episode(s): return" in played.stdout


@pytest.fixture(scope="module")
def never_ending_run(tmp_path_factory):
    """A run on NeverEndingWhenAsked-v0, trained while its episodes end (NEVER_ENDS unset)."""
    logdir = tmp_path_factory.mktemp("never-ending")
    result = run_cli("experiments.train", "--env", "tests.envs:NeverEndingWhenAsked-v0", "--epochs", "1",
                     "--batch-size", "50", "--num-envs", "2", "--hidden", "8", "--logdir", str(logdir),
                     "--run-name", "r")
    assert result.returncode == 0, result.stderr
    return next(logdir.rglob("config.json")).parent


@pytest.mark.slow
def test_play_stops_an_episode_that_never_ends_at_the_cap_in_one_line(never_ending_run):
    import os

    # In a process of its own, with a time limit: a play without the cap would never end here. NEVER_ENDS: the
    # env's episodes no longer end, and it has no time limit.
    result = run_module("experiments.play", str(never_ending_run), "--episodes", "1", timeout=120,
                        env={**os.environ, "NEVER_ENDS": "1"})
    assert_usage_error(result, "error: env 'NeverEndingWhenAsked-v0': an episode ran 10000 steps without ending, "
                               "past the cap of 10000 (max(10 x the run's batch size, 10000)); register the env with "
                               "max_episode_steps, or wrap it in gymnasium.wrappers.TimeLimit")


def test_the_cap_of_a_played_episode_is_the_env_s_time_limit_when_it_has_one():
    import tests.envs  # noqa: F401
    from blocs.collector import EpisodeCap

    assert EpisodeCap.of("CounterTruncated-v0", 5000) == ("env 'CounterTruncated-v0'", 4, "its max_episode_steps")
    assert EpisodeCap.of("NeverEndingWithLimit-v0", 50).steps == 20_000  # longer than the default cap: kept
    assert EpisodeCap.of("NeverEnding-v0", 5000)[1:] == (50_000, "max(10 x the run's batch size, 10000)")
    assert EpisodeCap.of("NeverEnding-v0", 50).steps == 10_000
    EpisodeCap.of("NeverEnding-v0", 50).check(10_000, done=True)  # an episode that ends at the cap is fine


def test_a_recorded_episode_that_never_ends_stops_training_at_the_cap():
    """The episode a run records (--record-every K) is played one step at a time like play's: capped too."""
    import types

    import numpy as np

    from blocs.config import Config
    from blocs.errors import UserCodeError
    from experiments.episodes.play_env import InProcessEnv
    from experiments.episodes.watch import Watcher

    class Agent:  # what the watcher asks of the trainer's agent
        discrete, calls = True, 0

        def random_state(self):
            return {}

        def set_random_state(self, state):
            pass

        def set_sampling_stream(self, seed, position):
            pass

        def act(self, obs):
            self.calls += 1
            assert self.calls <= 20_000, "the recorded episode went on past the cap"  # fails, never hangs
            return np.zeros(len(obs), np.int32)

    watcher = Watcher.__new__(Watcher)  # without its rendering children: only its episode is played here
    watcher.config = Config(env_id="tests.envs:NeverEnding-v0", batch_size=50)
    watcher.trainer, watcher.env = types.SimpleNamespace(agent=Agent()), InProcessEnv("tests.envs:NeverEnding-v0")
    with pytest.raises(UserCodeError, match=r"env 'NeverEnding-v0': an episode ran 10000 steps without ending, "
                                            r"past the cap of 10000"):
        watcher._play(seed=0)
    watcher.env.close()


def test_an_env_failing_in_play_is_one_line_naming_it(never_ending_run, tmp_path):
    import json
    import shutil

    run = tmp_path / "run"
    shutil.copytree(never_ending_run, run)
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "env_id": "tests.envs:BrokenStep-v0"}))
    assert_usage_error(run_cli("experiments.play", str(run), "--episodes", "1"),
                       "error: env 'BrokenStep-v0': step() raised RuntimeError: the simulator crashed")
