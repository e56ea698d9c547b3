"""The presets beyond the essay: learning targets on several seeds, smokes of the expensive ones, the
reproduction command, and the errors for a missing extra."""
import struct

import numpy as np
import pytest

from agents.trainer import Trainer
from experiments.presets import PRESETS, TARGETS, Target, epoch_reaching, first_epoch_reaching, get_preset, \
    moving_average
from tests.helpers import assert_usage_error, run_cli, run_module


def test_every_preset_has_a_target_and_the_issue_budgets():
    assert set(TARGETS) == set(PRESETS)
    assert (PRESETS["cartpole-v1"].env_id, PRESETS["cartpole-v1"].epochs, PRESETS["cartpole-v1"].batch_size) == \
        ("CartPole-v1", 100, 5000)
    assert (PRESETS["acrobot"].env_id, PRESETS["acrobot"].epochs, PRESETS["acrobot"].batch_size) == \
        ("Acrobot-v1", 100, 5000)
    assert (PRESETS["inverted-pendulum"].env_id, PRESETS["inverted-pendulum"].epochs,
            PRESETS["inverted-pendulum"].batch_size) == ("InvertedPendulum-v5", 100, 5000)
    lunar = PRESETS["lunarlander"]
    assert lunar.env_id == "LunarLander-v3" and lunar.epochs * lunar.batch_size <= 2_000_000
    assert [TARGETS[name].threshold for name in ("cartpole-v1", "acrobot", "lunarlander", "inverted-pendulum")] \
        == [475.0, -100.0, 100.0, 950.0]


def test_moving_average_and_first_epoch_by_hand():
    np.testing.assert_allclose(moving_average([1, 2, 3, 4, 5, 6], 5), [1, 1.5, 2, 2.5, 3, 4])
    assert first_epoch_reaching([0, 10, 10, 10, 10, 10], 10) == 5
    assert first_epoch_reaching([45, 0, 0, 0, 0], 10) is None  # average 9
    rows = [{"return_mean": r, "env_steps": 1000 * (i + 1)} for i, r in enumerate([0, 10, 10, 10, 10, 10])]
    assert epoch_reaching(rows, Target(10.0)) == 5
    assert epoch_reaching(rows, Target(10.0, max_env_steps=6000)) == 5
    assert epoch_reaching(rows, Target(10.0, max_env_steps=5999)) is None  # reached, but past the step budget


def train_until_target(preset, seed):
    """Train epoch by epoch and stop once the target is met; returns (reached epoch or None, returns)."""
    config = get_preset(preset).replace(seed=seed)
    target = TARGETS[preset]
    rows = []
    with Trainer(config) as trainer:
        while trainer.epoch < config.epochs:
            rows += trainer.train(epochs=trainer.epoch + 1)
            if epoch_reaching(rows, target) is not None:
                break
    return epoch_reaching(rows, target), [row["return_mean"] for row in rows]


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["cartpole-v1", "inverted-pendulum"])
@pytest.mark.parametrize("seed", range(3))
def test_preset_reaches_its_target(preset, seed):
    reached, returns = train_until_target(preset, seed)
    best = moving_average(returns).max()
    assert reached is not None, \
        f"{preset} seed {seed}: best 5-epoch average {best:.1f} < {TARGETS[preset].threshold} in {len(returns)} epochs"


SMOKE_EPOCHS = 4


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["acrobot", "lunarlander"])
def test_expensive_presets_improve_over_the_first_epoch(preset):
    """A short smoke: averaged over 3 seeds, the last epochs' mean return beats the first epoch's."""
    first, last = [], []
    for seed in range(3):
        config = get_preset(preset).replace(seed=seed, epochs=SMOKE_EPOCHS)
        with Trainer(config) as trainer:
            returns = [row["return_mean"] for row in trainer.train()]
        first.append(returns[0])
        last.append(np.mean(returns[-2:]))
    assert np.mean(last) > np.mean(first), f"{preset}: first epochs {first}, last epochs {last}"


@pytest.mark.slow  # a whole-tool run: four trainings on two workers, each importing TensorFlow
def test_reproduce_writes_the_table_and_curves(tmp_path):
    out, logdir = tmp_path / "docs", tmp_path / "logs"
    result = run_cli("experiments.reproduce", "--presets", "cartpole-v1,inverted-pendulum", "--seeds", "0,1",
                     "--epochs", "2", "--jobs", "2", "--logdir", str(logdir), "--out", str(out))
    assert result.returncode == 0, result.stderr
    table = (out / "results.md").read_text()
    assert "| `cartpole-v1` | CartPole-v1 | ≥ 475 | 0,1 |" in table
    assert "| `inverted-pendulum` | InvertedPendulum-v5 | ≥ 950 | 0,1 |" in table
    assert "0/2: –, –" in table and "cores" in table
    for preset in ("cartpole-v1", "inverted-pendulum"):
        png = (out / "curves" / f"{preset}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        width, height = struct.unpack(">II", png[16:24])
        assert width > 300 and height > 200
        assert (logdir / preset / "seed-0" / "progress.csv").exists()
        assert (logdir / preset / "seed-1" / "config.json").exists()


@pytest.mark.parametrize("args, message", [
    (("--presets", "nope"), "unknown preset(s) nope"),
    (("--seeds", "x"), "expected seeds >= 0 and < 2**63 such as 0-9"),
    (("cartpole-v1", "--presets", "acrobot"), "either as arguments or with --presets, not both"),
    (("--jobs", "0"), "--jobs must be >= 1"),
])
def test_reproduce_bad_input(tmp_path, args, message):
    result = run_module("experiments.reproduce", *args, "--out", str(tmp_path / "docs"),
                        "--logdir", str(tmp_path / "logs"))
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "docs").exists() and not (tmp_path / "logs").exists()


def test_reproduce_refuses_an_out_that_is_a_file_before_training(tmp_path):
    out = tmp_path / "results"
    out.write_text("mine")
    result = run_cli("experiments.reproduce", "--presets", "cartpole-v1", "--seeds", "0", "--out", str(out),
                     "--logdir", str(tmp_path / "logs"))
    assert_usage_error(result, f"--out {str(out)!r} is a file, not a folder; pass a folder")
    assert out.read_text() == "mine" and not (tmp_path / "logs").exists()


BLOCKED_TRAIN = ("import sys; sys.modules[{module!r}] = None; from experiments.cli.arguments import run_main; "
                 "from experiments.train import main, PROG; sys.exit(run_main(main, sys.argv[1:], prog=PROG))")


@pytest.mark.parametrize("module, env_id, extra", [
    ("Box2D", "LunarLander-v3", "box2d"),
    ("mujoco", "InvertedPendulum-v5", "mujoco"),
])
def test_missing_extra_names_the_extra_and_the_pip_command(tmp_path, module, env_id, extra):
    import subprocess
    import sys

    from tests.helpers import ROOT

    result = subprocess.run([sys.executable, "-c", BLOCKED_TRAIN.format(module=module), "--env", env_id,
                             "--logdir", str(tmp_path / "logs")], cwd=ROOT, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert f"env {env_id!r} needs the {extra!r} extra" in lines[0]
    assert f"pip install 'reinforce-blocs[{extra}]'" in lines[0]
    assert not (tmp_path / "logs").exists()


RENDER = ("import blocs.envs, gymnasium as gym; env = gym.make({env_id!r}, render_mode='rgb_array'); "
          "env.reset(seed=0); frame = env.render(); env.close(); "
          "print(frame.ndim, frame.shape[2], frame.shape[0] >= 200, frame.std() > 0)")


@pytest.mark.parametrize("env_id", ["LunarLander-v3", "InvertedPendulum-v5"])
def test_rgb_array_rendering_works_headless(env_id):
    """Frames without a display (MuJoCo through EGL). In a process without TensorFlow: MuJoCo's EGL
    renderer and TensorFlow crash each other when loaded in one process on this stack."""
    import os
    import subprocess
    import sys

    from tests.helpers import ROOT

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL")}
    result = subprocess.run([sys.executable, "-c", RENDER.format(env_id=env_id)], cwd=ROOT, env=env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.split() == ["3", "3", "True", "True"]


FAST_SEEDS = (0, 1, 2)
"""The fast presets' guard: three of the seeds that chose nothing (docs/presets.md has every seed measured, the
tuning ones 100-119 and the held-out ones 0-9 and 200-219); each run stops once solved."""


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["fast-cartpole", "fast-cartpole-v1"])
def test_a_fast_preset_solves_cartpole_within_its_targets(preset):
    target = TARGETS[preset]
    solved = []
    for seed in FAST_SEEDS:
        with Trainer(PRESETS[preset].replace(seed=seed)) as trainer:
            trainer.train(should_stop=lambda: trainer.solved.env_steps is not None)
            solved.append(trainer.solved.env_steps)
    assert None not in solved, f"{preset}: seeds {FAST_SEEDS} solved at {solved} (None: not within its epochs)"
    assert max(solved) <= target.solve_max and np.median(solved) <= target.solve_median, solved
