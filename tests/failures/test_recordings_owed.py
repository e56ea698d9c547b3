"""Recordings that are never lost: a recorded episode is owed its film until the film exists, whatever ends the
run (a SIGKILL of the training, of a sweep, a renderer that fails, a recorded episode that fails, a folder
that cannot be written), and the next ``--resume`` films what is owed; the run's files agree with each other
after every failure, and its one line names the recording and the command that makes the films."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from tests.helpers import ROOT, run_cli
from tests.recording_envs import FAULT

SMALL = ("--batch-size", "300", "--num-envs", "2", "--hidden", "8")
WAIT_LIMIT = 240  # seconds: a guard against a hung child, not a timing assertion
ENV = "tests.recording_envs:Filmed-v0"


def scheduled(every, total):
    return [e for e in range(total) if e % every == 0 or e == total - 1]


def epochs_done(run):
    path = run / "checkpoints" / "last.json"
    return json.loads(path.read_text())["epochs_done"] if path.exists() else 0


def progress_rows(run):
    path = run / "progress.csv"
    return max(len(path.read_text().splitlines()) - 1, 0) if path.exists() else 0


def filmed(run):
    """The epochs of ``run`` with a film: a GIF that PIL opens, with as many frames as its record says."""
    from PIL import Image

    epochs = []
    for name in sorted(os.listdir(run / "videos")):
        if not name.endswith(".json"):
            continue
        record = json.loads((run / "videos" / name).read_text())
        gif = run / "videos" / name.replace(".json", ".gif")
        if record.get("film") != "done":
            continue
        with Image.open(gif) as image:
            assert image.n_frames == record["frames"] == record["length"] + 1, name
        epochs.append(record["epoch"])
    return epochs


def films_on_disk(run):
    return sorted(int(name[6:11]) for name in os.listdir(run / "videos") if name.endswith(".gif")) \
        if (run / "videos").exists() else []


def kill_when(args, run, done, env_extra):
    """Start ``python -m ARGS`` in a session of its own, SIGKILL the whole session (the command, its workers and
    its rendering processes) once ``run`` has ``done`` epochs in its ``last`` checkpoint."""
    proc = subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env={**os.environ, **env_extra})
    deadline = time.monotonic() + WAIT_LIMIT
    try:
        while epochs_done(run) < done:
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() < deadline, "the run never got there"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    assert proc.returncode == -signal.SIGKILL


def owed_line_of(stderr):
    return [line for line in stderr.splitlines() if line.startswith("filming ") and " owed " in line]


@pytest.mark.slow
def test_a_killed_recording_run_films_every_owed_episode_on_resume(tmp_path):
    run = tmp_path / "essay-cartpole@tests.recording_envs-Filmed-v0" / "k"
    kill_when(("experiments.train", *SMALL, "--env", ENV, "--epochs", "16", "--record-every", "3",
               "--logdir", str(tmp_path), "--run-name", "k"), run, 8, {FAULT: "slow-render"})
    done = epochs_done(run)
    owed = [e for e in scheduled(3, 16) if e < done and e not in filmed(run)]
    assert owed, "every film was written before the kill: nothing to test"
    result = run_cli("experiments.train", "--resume", str(run))
    assert result.returncode == 0, result.stderr
    assert owed_line_of(result.stderr) == [f"filming {len(owed)} owed episode(s): epoch(s) "
                                           f"{', '.join(map(str, owed))}"]
    assert filmed(run) == films_on_disk(run) == scheduled(3, 16)  # none missing, none twice
    assert progress_rows(run) == epochs_done(run) == 16


@pytest.mark.slow  # a sweep on its worker pool, killed, then resumed
def test_a_killed_sweep_films_every_owed_episode_on_resume(tmp_path):
    run = tmp_path / "s" / "base" / "seed-0"
    kill_when(("experiments.sweep", *SMALL, "--env", ENV, "--epochs", "12", "--record-every", "3", "--seeds", "0",
               "--workers", "1", "--logdir", str(tmp_path), "--name", "s"), run, 7, {FAULT: "slow-render"})
    owed = [e for e in scheduled(3, 12) if e < epochs_done(run) and e not in filmed(run)]
    assert owed
    result = run_cli("experiments.sweep", "--resume", str(tmp_path / "s"))
    assert result.returncode == 0, result.stdout + result.stderr
    assert filmed(run) == films_on_disk(run) == scheduled(3, 12)
    assert any(f"owed episode(s): epoch(s) {', '.join(map(str, owed))}" in line
               for line in (run / "console.log").read_text().splitlines())


def last_error(result):
    lines = result.stderr.strip().splitlines()
    assert lines and "Traceback" not in result.stderr, result.stderr
    return lines[-1]


@pytest.mark.slow
def test_a_renderer_that_fails_stops_the_run_with_its_files_agreeing_and_resume_makes_the_films(
        tmp_path, monkeypatch):
    monkeypatch.setenv(FAULT, "render-raises")
    result = run_cli("experiments.train", *SMALL, "--env", ENV, "--epochs", "8", "--record-every", "1",
                     "--logdir", str(tmp_path), "--run-name", "r")
    run = tmp_path / "essay-cartpole@tests.recording_envs-Filmed-v0" / "r"
    assert result.returncode == 3  # the env's render() failed once training ran: not a refusal (2)
    line = last_error(result)
    assert "the episode recorded after epoch 0: env 'Filmed-v0' failed while filming an episode with render mode " \
           "'rgb_array' (RuntimeError: the renderer crashed); training stopped, " in line, line
    assert "play without" not in line and "--record/--render" not in line  # play's flags, not train's
    assert progress_rows(run) == epochs_done(run) > 0  # the files agree
    assert f"the films of epoch(s) {', '.join(map(str, range(epochs_done(run))))} were not written" in line
    assert line.endswith(f" -m experiments.train --resume {run}"), line
    assert filmed(run) == []
    monkeypatch.delenv(FAULT)
    resumed = run_cli("experiments.train", "--resume", str(run))
    assert resumed.returncode == 0, resumed.stderr
    assert filmed(run) == films_on_disk(run) == list(range(8))


def test_a_run_trained_to_its_end_that_owes_films_makes_them_on_resume(tmp_path, monkeypatch):
    """The film of its only epoch fails once training is over: resume makes it, exit 0, then refuses."""
    monkeypatch.setenv(FAULT, "render-raises")
    result = run_cli("experiments.train", *SMALL, "--env", ENV, "--epochs", "1", "--record-every", "1",
                     "--logdir", str(tmp_path), "--run-name", "r")
    run = tmp_path / "essay-cartpole@tests.recording_envs-Filmed-v0" / "r"
    assert result.returncode == 3
    line = last_error(result)
    assert "(RuntimeError: the renderer crashed); the training is kept; the films of epoch(s) 0 were not written: " \
           "fix it, then make them with: " in line, line
    assert line.endswith(f" -m experiments.train --resume {run}"), line
    assert progress_rows(run) == epochs_done(run) == 1
    strip = run_cli("experiments.play", str(run), "--film-strip", str(tmp_path / "s.png"))
    assert strip.returncode == 2 and "the recorded episode(s) of epoch(s) 0 have no film yet (they are owed): " \
                                   "make them with: " in strip.stderr
    monkeypatch.delenv(FAULT)
    resumed = run_cli("experiments.train", "--resume", str(run))
    assert resumed.returncode == 0, resumed.stderr
    assert "all 1 epochs are trained: it films the episodes it owes" in resumed.stdout
    assert owed_line_of(resumed.stderr) == ["filming 1 owed episode(s): epoch(s) 0"]
    assert filmed(run) == [0] and progress_rows(run) == epochs_done(run) == 1
    again = run_cli("experiments.train", "--resume", str(run))
    assert again.returncode == 2 and "has completed 1 of 1 epochs" in again.stderr


@pytest.mark.parametrize("fault, env, said", [
    ("recorded-step-raises", "Filmed-v0", "env 'Filmed-v0': step() raised RuntimeError: the simulator crashed"),
    ("recorded-never-ends", "FilmedNoLimit-v0", "env 'FilmedNoLimit-v0': an episode ran 10000 steps without "
                                                "ending, past the cap of 10000"),
])
@pytest.mark.slow
def test_a_recorded_episode_that_fails_is_named_and_played_again_on_resume(tmp_path, monkeypatch, fault, env, said):
    """Only the recorded episode fails: its epoch is complete and saved (row, best and last agree), the line
    names the recording, exit code 3; once the env is fixed, resume plays that episode from the checkpoint."""
    monkeypatch.setenv(FAULT, fault)
    result = run_cli("experiments.train", *SMALL, "--env", f"tests.recording_envs:{env}", "--epochs", "3",
                     "--record-every", "1", "--logdir", str(tmp_path), "--run-name", "r")
    run = tmp_path / f"essay-cartpole@tests.recording_envs-{env}" / "r"
    assert result.returncode == 3
    line = last_error(result)
    assert f"error: the episode recorded after epoch 0: {said}" in line, line
    assert f"training stopped, 1 completed epoch(s) are saved in {run}; the films of epoch(s) 0 were not " \
           f"written: fix it, then make them and train on with: " in line, line
    assert progress_rows(run) == epochs_done(run) == 1
    assert (run / "checkpoints" / "best.json").exists()
    monkeypatch.delenv(FAULT)
    resumed = run_cli("experiments.train", "--resume", str(run))
    assert resumed.returncode == 0, resumed.stderr
    assert owed_line_of(resumed.stderr) == ["filming 1 owed episode(s): epoch(s) 0"]
    assert filmed(run) == films_on_disk(run) == [0, 1, 2]


@pytest.fixture
def read_only_videos(tmp_path):
    """A function that puts a read-only tmpfs holding a copy of ``run``'s videos/ over it; unmounted after."""
    mounts = []

    def mount(run):
        videos = run / "videos"
        kept = {name: (videos / name).read_bytes() for name in os.listdir(videos)}
        result = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(videos)],
                                capture_output=True, text=True)
        if result.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({result.stderr.strip()})")
        mounts.append(videos)
        for name, data in kept.items():
            (videos / name).write_bytes(data)
        subprocess.run(["mount", "-o", "remount,ro", str(videos)], check=True)

    def unmount():
        while mounts:
            subprocess.run(["umount", "-l", str(mounts.pop())], capture_output=True)

    yield mount, unmount
    unmount()


@pytest.mark.slow
def test_a_record_that_cannot_be_written_stops_the_run_and_its_episode_is_played_again(tmp_path, read_only_videos):
    """videos/ read-only: the epoch whose record cannot be written is saved, the line names the file; once
    videos/ can be written, resume plays that epoch's episode again from the checkpoint: the very episode a run
    straight through records."""
    mount, unmount = read_only_videos
    straight = run_cli("experiments.train", *SMALL, "--epochs", "4", "--record-every", "1",
                       "--logdir", str(tmp_path), "--run-name", "straight")
    assert straight.returncode == 0, straight.stderr
    first = run_cli("experiments.train", *SMALL, "--epochs", "2", "--record-every", "1",
                    "--logdir", str(tmp_path), "--run-name", "r")
    assert first.returncode == 0, first.stderr
    run = tmp_path / "essay-cartpole" / "r"
    mount(run)
    result = run_cli("experiments.train", "--resume", str(run), "--epochs", "4")
    assert result.returncode == 2
    line = last_error(result)
    assert f"the episode recorded after epoch 2: cannot write {run / 'videos' / 'epoch-00002.json'}: " \
           f"Read-only file system" in line, line
    assert "training stopped, 3 completed epoch(s) are saved" in line and "fix the disk" in line
    assert progress_rows(run) == epochs_done(run) == 3
    unmount()
    assert films_on_disk(run) == [0, 1]  # what was there before the mount
    resumed = run_cli("experiments.train", "--resume", str(run))
    assert resumed.returncode == 0, resumed.stderr
    assert owed_line_of(resumed.stderr) == ["filming 1 owed episode(s): epoch(s) 2"]
    assert filmed(run) == films_on_disk(run) == [0, 1, 2, 3]
    for epoch in (2, 3):
        replayed, played = (json.loads((folder / "videos" / f"epoch-{epoch:05d}.json").read_text())
                            for folder in (run, tmp_path / "essay-cartpole" / "straight"))
        assert {k: replayed[k] for k in ("seed", "return", "length", "actions")} == \
               {k: played[k] for k in ("seed", "return", "length", "actions")}


def run_process(module, *args, fault=None):
    """``python -m MODULE ARGS`` in a process of its own, with the recording envs' ``fault`` (none by default)."""
    env = {key: value for key, value in os.environ.items() if key != FAULT}
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], cwd=ROOT, capture_output=True, text=True,
                          env={**env, **({FAULT: fault} if fault else {})}, timeout=WAIT_LIMIT)


def last_epoch_failed(tmp_path, fault, env):
    """A run of 2 epochs recording every 3rd (epochs 0 and 1 filmed), resumed to 3 with ``fault``: the episode
    recorded after epoch 2, the run's last, fails while it is played. Returns the run and the resume's line."""
    first = run_process("experiments.train", *SMALL, "--env", f"tests.recording_envs:{env}", "--epochs", "2",
                        "--record-every", "3", "--logdir", tmp_path, "--run-name", "r")
    assert first.returncode == 0, first.stderr
    run = tmp_path / f"essay-cartpole@tests.recording_envs-{env}" / "r"
    assert filmed(run) == [0, 1]
    failed = run_process("experiments.train", "--resume", run, "--epochs", "3", fault=fault)
    assert failed.returncode == 3, failed.stderr
    return run, last_error(failed)


@pytest.mark.parametrize("fault, env, said, total", [
    ("recorded-step-raises", "Filmed-v0", "env 'Filmed-v0': step() raised RuntimeError: the simulator crashed", 3),
    ("recorded-step-raises", "Filmed-v0", "env 'Filmed-v0': step() raised RuntimeError: the simulator crashed", 5),
    ("recorded-never-ends", "FilmedNoLimit-v0", "env 'FilmedNoLimit-v0': an episode ran 10000 steps without "
                                                "ending, past the cap of 10000", 5),
])
@pytest.mark.slow
def test_the_failed_recording_of_a_runs_last_epoch_is_filmed_by_a_resume_to_as_many_or_more_epochs(
        tmp_path, fault, env, said, total):
    """Epoch 2 was recorded as the run's last; a resume with --epochs 3 films it, and so does one with --epochs 5,
    where epoch 2 is no longer the last (nor on the every-3rd schedule), then trains on."""
    run, line = last_epoch_failed(tmp_path, fault, env)
    assert f"error: the episode recorded after epoch 2: {said}" in line, line
    assert "; the training is kept; the films of epoch(s) 2 were not written: fix it, then make them with: " in line
    assert line.endswith(f" -m experiments.train --resume {run}"), line
    assert progress_rows(run) == epochs_done(run) == 3 and not (run / "videos" / "epoch-00002.json").exists()
    resumed = run_process("experiments.train", "--resume", run, "--epochs", total)
    assert resumed.returncode == 0, resumed.stderr
    assert owed_line_of(resumed.stderr) == ["filming 1 owed episode(s): epoch(s) 2"]
    assert filmed(run) == films_on_disk(run) == [0, 1, 2] + [e for e in scheduled(3, total) if e > 2]
    assert progress_rows(run) == epochs_done(run) == total


@pytest.mark.slow
def test_a_resume_to_more_epochs_whose_env_still_fails_the_last_epochs_recording_keeps_it_owed(tmp_path):
    """The resume plays epoch 2's episode again before training on: it fails again, in one line, with nothing
    trained and the session recorded as failed; the resume after the fix films it and trains to the new total."""
    run, _ = last_epoch_failed(tmp_path, "recorded-step-raises", "Filmed-v0")
    again = run_process("experiments.train", "--resume", run, "--epochs", "5", fault="recorded-step-raises")
    assert again.returncode == 3, again.stderr
    assert owed_line_of(again.stderr) == ["filming 1 owed episode(s): epoch(s) 2"]
    line = last_error(again)
    assert "error: the episode recorded after epoch 2: env 'Filmed-v0': step() raised RuntimeError: the simulator " \
           "crashed; training stopped, 3 completed epoch(s) are saved in " in line, line
    assert "the films of epoch(s) 2 were not written: fix it, then make them and train on with: " in line, line
    assert progress_rows(run) == epochs_done(run) == 3
    session = json.loads((run / "run.json").read_text())["sessions"][-1]
    assert session["status"] == "failed" and "the episode recorded after epoch 2: " in session["reason"], session
    resumed = run_process("experiments.train", "--resume", run)
    assert resumed.returncode == 0, resumed.stderr
    assert owed_line_of(resumed.stderr) == ["filming 1 owed episode(s): epoch(s) 2"]
    assert filmed(run) == films_on_disk(run) == [0, 1, 2, 3, 4]
    assert progress_rows(run) == epochs_done(run) == 5
