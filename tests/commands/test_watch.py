"""Watching a run learn (``--record-every K``): the same numbers with and without recording, the episodes in
``videos/`` and the event file at the scheduled epochs (after a resume too), an env that cannot render refused
before training, the film strip, and ``--render-training``."""
import csv
import glob
import json
import os
import shutil
import subprocess
import time

import pytest

from tests.helpers import made_once, run_cli

SMALL = ("--batch-size", "300", "--num-envs", "2", "--hidden", "8")
TIME_COLUMNS = ("seconds", "time_sampling", "time_weights", "time_update")


def train(logdir, name, *flags):
    result = run_cli("experiments.train", *SMALL, "--logdir", str(logdir), "--run-name", name, *flags)
    assert result.returncode == 0, result.stderr
    return logdir / "essay-cartpole" / name


def progress_without_time(run_dir):
    with open(os.path.join(run_dir, "progress.csv"), newline="") as f:
        return [{k: v for k, v in row.items() if k not in TIME_COLUMNS} for row in csv.DictReader(f)]


def watch_events(run_dir):
    """(tag, step) -> value of the watch/ tags over every event file, keeping each occurrence (in a list)."""
    from blocs.tf1 import tf1

    events = {}
    for path in sorted(glob.glob(os.path.join(run_dir, "events.out.tfevents.*"))):
        for event in tf1.train.summary_iterator(path):
            for value in event.summary.value:
                if value.tag.startswith("watch/"):
                    events.setdefault((value.tag, event.step), []).append(value)
    return events


def recorded_steps(events, tag="watch/episode"):
    return sorted(step for (t, step), values in events.items() if t == tag for _ in values)


def test_the_schedule_and_the_episode_seeds():
    from experiments.episodes.watch import episode_seed, is_recorded

    assert [e for e in range(12) if is_recorded(e, 5, 12)] == [0, 5, 10, 11]
    assert [e for e in range(10) if is_recorded(e, 5, 10)] == [0, 5, 9]
    assert not any(is_recorded(e, 0, 10) for e in range(10))
    seeds = {episode_seed(0, e) for e in range(100)} | {episode_seed(1, e) for e in range(100)}
    assert len(seeds) == 200 and all(0 <= s < 2 ** 63 for s in seeds)
    assert episode_seed(3, 7) == episode_seed(3, 7)


def test_recording_changes_no_training_number_and_writes_the_scheduled_episodes(tmp_path):
    plain = train(tmp_path, "plain", "--epochs", "6")
    watched = train(tmp_path, "watched", "--epochs", "6", "--record-every", "5")
    assert progress_without_time(watched) == progress_without_time(plain)
    assert not os.path.exists(plain / "videos")
    assert sorted(os.listdir(watched / "videos")) == ["epoch-00000.gif", "epoch-00000.json", "epoch-00005.gif",
                                                      "epoch-00005.json"]
    events = watch_events(watched)
    assert recorded_steps(events) == [0, 5]
    for epoch in (0, 5):
        with open(watched / "videos" / f"epoch-{epoch:05d}.json") as f:
            record = json.load(f)
        gif = (watched / "videos" / f"epoch-{epoch:05d}.gif").read_bytes()
        image = events[("watch/episode", epoch)][0].image
        assert image.encoded_image_string == gif and gif.startswith(b"GIF8")
        assert events[("watch/return", epoch)][0].simple_value == record["return"]
        assert events[("watch/length", epoch)][0].simple_value == record["length"] == record["frames"] - 1
        assert record["return"] == record["length"]  # CartPole: 1 per step


@pytest.mark.slow
def test_resume_continues_the_schedule(tmp_path):
    run = train(tmp_path, "r", "--epochs", "3", "--record-every", "2")
    result = run_cli("experiments.train", "--resume", str(run), "--epochs", "6")
    assert result.returncode == 0, result.stderr
    assert recorded_steps(watch_events(run)) == [0, 2, 4, 5]  # none twice, none missing
    assert sorted(f for f in os.listdir(run / "videos") if f.endswith(".gif")) == [
        f"epoch-{e:05d}.gif" for e in (0, 2, 4, 5)]


def test_an_env_that_cannot_render_is_refused_before_training(tmp_path):
    result = run_cli("experiments.train", *SMALL, "--env", "tests.envs:BoxEcho-v0", "--record-every", "2",
                     "--epochs", "2", "--logdir", str(tmp_path))
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "python -m experiments.train: error: env 'BoxEcho-v0' cannot render 'rgb_array' (its render modes: none)"]
    assert "epoch" not in result.stdout and os.listdir(tmp_path) == []


@pytest.mark.parametrize("flags, message", [
    (("--record-every", "-1"), "invalid record_every=-1: must be >= 0 (0: no recording)"),
    (("--render-training",), "invalid render_training=True: must be False unless record_every >= 1"),
])
def test_bad_recording_flags_are_one_line(tmp_path, flags, message):
    result = run_cli("experiments.train", *SMALL, *flags, "--logdir", str(tmp_path))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and message in result.stderr
    assert os.listdir(tmp_path) == []


@pytest.mark.slow
def test_the_film_strip_has_one_row_per_recorded_epoch(tmp_path):
    from PIL import Image

    from experiments.episodes import film_strip

    run = train(tmp_path, "f", "--epochs", "4", "--record-every", "2", "--record-deterministic")
    with open(run / "videos" / "epoch-00002.json") as f:
        assert json.load(f)["deterministic"] is True
    out = tmp_path / "strip.png"
    result = run_cli("experiments.play", str(run), "--film-strip", str(out))
    assert result.returncode == 0, result.stderr
    assert "drew 3 recorded epoch(s)" in result.stdout  # epochs 0, 2, 3
    image = Image.open(out)
    row_height = (image.height - film_strip.GAP) / 3
    assert row_height == int(row_height) and row_height > film_strip.GAP
    assert image.width == film_strip.LABEL_WIDTH + film_strip.FRAMES_ACROSS * (film_strip.FRAME_WIDTH + film_strip.GAP)
    empty = run_cli("experiments.play", str(train(tmp_path, "none", "--epochs", "1")), "--film-strip", str(out))
    assert empty.returncode == 2 and "has no recorded episode that can be drawn" in empty.stderr
    assert len(empty.stderr.strip().splitlines()) == 1


def test_render_training_without_a_display_is_one_line(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = run_cli("experiments.train", *SMALL, "--record-every", "1", "--render-training", "--epochs", "1",
                     "--logdir", str(tmp_path))
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "python -m experiments.train: error: --render-training needs a display and none is set (DISPLAY); "
        "record headless with --record-every K alone and look at the run folder's videos/"]
    assert os.listdir(tmp_path) == []


def free_display() -> int:
    """A display number whose X socket and lock file are free."""
    for number in range(99, 200):
        if not os.path.exists(f"/tmp/.X11-unix/X{number}") and not os.path.exists(f"/tmp/.X{number}-lock"):
            return number
    pytest.skip("no free X display number between 99 and 199")


@pytest.fixture
def virtual_display(monkeypatch):
    """A started Xvfb (skipped with the reason when it cannot be started), as DISPLAY; stopped after."""
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (Debian: apt-get install xvfb)")
    number = free_display()
    process = subprocess.Popen(["Xvfb", f":{number}", "-nolisten", "tcp", "-screen", "0", "800x600x24"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        for _ in range(100):
            if os.path.exists(f"/tmp/.X11-unix/X{number}"):
                break
            if process.poll() is not None:
                pytest.skip(f"Xvfb could not be started: {process.stderr.read().decode(errors='replace')[-200:]}")
            time.sleep(0.05)
        else:
            pytest.skip("Xvfb started but its display did not appear within 5 s")
        monkeypatch.setenv("DISPLAY", f":{number}")
        yield number
    finally:
        process.terminate()
        process.wait(10)


def test_render_training_shows_the_episodes_in_a_window(tmp_path, virtual_display):
    run = train(tmp_path, "w", "--epochs", "2", "--record-every", "1", "--render-training")
    assert sorted(f for f in os.listdir(run / "videos") if f.endswith(".gif")) == ["epoch-00000.gif",
                                                                                  "epoch-00001.gif"]



@pytest.mark.slow  # a whole sweep on its worker pool
def test_a_sweep_records_in_every_run(tmp_path):
    """Its runs train in daemonic worker processes, which start their own rendering child."""
    result = run_cli("experiments.sweep", *SMALL, "--epochs", "3", "--record-every", "2", "--seeds", "0-1",
                     "--workers", "2", "--logdir", str(tmp_path), "--name", "s")
    assert result.returncode == 0, result.stdout + result.stderr
    for seed in (0, 1):
        run = tmp_path / "s" / "base" / f"seed-{seed}"
        assert sorted(f for f in os.listdir(run / "videos") if f.endswith(".gif")) == ["epoch-00000.gif",
                                                                                      "epoch-00002.gif"]
        assert recorded_steps(watch_events(run)) == [0, 2]


@pytest.mark.slow
def test_a_mujoco_env_records_headless_next_to_tensorflow(tmp_path):
    """MuJoCo renders in the rendering process, away from TensorFlow: no crash, and the film is the episode
    played in training's process (the same number of steps)."""
    import imageio.v3 as iio

    pytest.importorskip("mujoco")
    result = run_cli("experiments.train", "--config", "inverted-pendulum", "--epochs", "1", "--batch-size", "100",
                     "--num-envs", "2", "--hidden", "8", "--record-every", "1", "--logdir", str(tmp_path),
                     "--run-name", "ip")
    assert result.returncode == 0, result.stderr
    videos = tmp_path / "inverted-pendulum" / "ip" / "videos"
    with open(videos / "epoch-00000.json") as f:
        record = json.load(f)
    frames = iio.imread(videos / "epoch-00000.gif")
    assert len(frames) == record["frames"] == record["length"] + 1
    assert frames[:, 20:].std() > 0  # a scene was drawn, not a blank


@pytest.mark.slow
def test_a_renderer_that_stops_answering_ends_the_run_in_one_line_with_its_training_kept(tmp_path, monkeypatch):
    """The second recorded episode's render() never returns: training finishes, then the wait for its film has a
    limit, says what it waits for, and ends in one line naming the env; every epoch is in the run's files."""
    from experiments.episodes import play_env

    monkeypatch.setattr(play_env, "FILM_SECONDS", 3.0)
    started = time.monotonic()
    result = run_cli("experiments.train", *SMALL, "--env", "tests.odd_envs:BlockingRender-v0", "--epochs", "3",
                     "--record-every", "1", "--logdir", str(tmp_path), "--run-name", "r")
    assert time.monotonic() - started < 60
    assert result.returncode == 3 and "Traceback" not in result.stderr, result.stderr  # the env fails, training ran
    lines = result.stderr.strip().splitlines()
    assert lines[-2].startswith("filming the recorded episode(s) of epoch(s) ")
    assert "'BlockingRender-v0': its rendering process gave no answer in 3 s while filming an episode" in lines[-1]
    assert "the training is kept; the films of epoch(s) 1, 2 were not written" in lines[-1]
    run = tmp_path / "essay-cartpole@tests.odd_envs-BlockingRender-v0" / "r"
    assert len(progress_without_time(run)) == 3
    assert json.loads((run / "checkpoints" / "last.json").read_text())["epochs_done"] == 3
    assert (run / "videos" / "epoch-00000.gif").exists() and not (run / "videos" / "epoch-00001.gif").exists()


def test_a_recording_run_says_where_its_films_are_and_how_to_see_them_at_once(tmp_path):
    result = run_cli("experiments.train", *SMALL, "--epochs", "2", "--record-every", "1", "--logdir", str(tmp_path),
                     "--run-name", "r")
    assert result.returncode == 0, result.stderr
    run = tmp_path / "essay-cartpole" / "r"
    (line,) = [ln for ln in result.stdout.splitlines() if ln.startswith("its recorded episodes: ")]
    assert f"{run / 'videos'} (all on one picture: " in line and f"{run} --film-strip {run / 'film-strip.png'})" in line
    assert (run / "videos" / "epoch-00001.gif").exists()


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    """A run with three recorded epochs (0, 1, 2), made once for every test of the run. Copy it to damage
    anything."""
    logdir, _ = made_once(tmp_path_factory, "recorded-run",
                          lambda logdir: str(train(logdir, "r", "--epochs", "3", "--record-every", "1")))
    return logdir / "essay-cartpole" / "r"


DAMAGES = {  # what is done to epoch 1's files -> what the line says of them
    "json-truncated": ("epoch-00001.json", lambda p: p.write_text(p.read_text()[:20]), "is not JSON"),
    "json-empty": ("epoch-00001.json", lambda p: p.write_text(""), "is not JSON"),
    "json-binary": ("epoch-00001.json", lambda p: p.write_bytes(b"\xff\xfe\x00GIF"), "cannot be read"),
    "json-list": ("epoch-00001.json", lambda p: p.write_text("[1, 2]"), "holds a JSON list, not an object"),
    "json-no-return": ("epoch-00001.json", lambda p: p.write_text('{"epoch": 1, "length": 9}'), "has no 'return'"),
    "json-text-length": ("epoch-00001.json", lambda p: p.write_text('{"epoch": 1, "return": 9, "length": "9"}'),
                         "has length='9', not a number"),
    "json-folder": ("epoch-00001.json", lambda p: (p.unlink(), p.mkdir()), "is a folder, not a file"),
    "gif-empty": ("epoch-00001.gif", lambda p: p.write_bytes(b""), "cannot be read as a GIF"),
    "gif-truncated": ("epoch-00001.gif", lambda p: p.write_bytes(p.read_bytes()[:200]), "cannot be read as a GIF"),
    "gif-garbage": ("epoch-00001.gif", lambda p: p.write_bytes(b"not a picture" * 10), "cannot be read as a GIF"),
}


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_a_damaged_recording_is_left_out_of_the_strip_in_one_line(recorded_run, tmp_path, damage):
    from PIL import Image

    name, spoil, said = DAMAGES[damage]
    run = tmp_path / "run"
    shutil.copytree(recorded_run, run)
    spoil(run / "videos" / name)
    out = tmp_path / "strip.png"
    result = run_cli("experiments.play", str(run), "--film-strip", str(out))
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert f"left out of the strip, as they cannot be read: videos/{name} {said}" in line, line
    assert "drew 2 recorded epoch(s)" in result.stdout  # what can be read is drawn
    assert Image.open(out).height > 0


@pytest.mark.parametrize("flags, message", [
    (("--film-strip", ""), "--film-strip needs a file name"),
    (("--film-strip", "s.png", "--record", "x.gif"), "--record play the run again: give one or the other"),
    (("--film-strip", "s.png", "--render", "human"), "--render play the run again"),
])
def test_the_film_strip_refuses_what_it_would_ignore(recorded_run, tmp_path, flags, message):
    result = run_cli("experiments.play", str(recorded_run), *flags, cwd=tmp_path)
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1 and message in result.stderr
    assert os.listdir(tmp_path) == []


def test_the_film_strip_takes_a_long_name_and_refuses_a_folder(recorded_run, tmp_path):
    long_name = tmp_path / ("s" * 246 + ".png")  # 250 characters: its temporary name must still fit
    result = run_cli("experiments.play", str(recorded_run), "--film-strip", str(long_name))
    assert result.returncode == 0 and long_name.exists(), result.stderr
    folder = tmp_path / "taken.png"
    folder.mkdir()
    refused = run_cli("experiments.play", str(recorded_run), "--film-strip", str(folder))
    assert refused.returncode == 2 and "is a folder; give a .png file name inside it" in refused.stderr
    assert sorted(os.listdir(tmp_path)) == sorted([long_name.name, "taken.png"])
