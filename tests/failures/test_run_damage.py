"""No run can damage another, and damage to a run's own files is refused or repaired only where provable."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from agents.checkpoint_store import Checkpoints
from blocs.config import Config
from blocs.errors import CheckpointError
from tests.helpers import ROOT, assert_usage_error, run_cli, snapshot


class FakeAgent:
    """What ``Checkpoints`` needs of an agent; ``save`` writes the two files a ``Saver`` writes."""

    def __init__(self, epoch=0):
        self.epoch = epoch
        self.env_steps = 10 * epoch
        self.train_seconds = 0.5 * epoch
        self.completed_state = {"sample_calls": epoch, "env": {"pending_seed": None, "generators": []}}
        self.config = Config()

    def save(self, path):
        for suffix in (".index", ".data-00000-of-00001"):
            with open(path + suffix, "w") as f:
                f.write(path)


def files(folder):
    return sorted(os.listdir(folder))


def train_epochs(checkpoints, epochs):
    agent = FakeAgent()
    for epoch in range(epochs):
        agent.epoch, agent.env_steps = epoch + 1, 10 * (epoch + 1)
        checkpoints.save_last(agent)
    return agent


# --- 1. glob characters in names --------------------------------------------------------------------------
def test_a_run_named_star_leaves_the_other_runs_checkpoints_alone(tmp_path):
    other = tmp_path / "exp" / "other" / "checkpoints"
    train_epochs(Checkpoints(str(other), keep=2), 2)
    before = files(other)
    train_epochs(Checkpoints(str(tmp_path / "exp" / "*" / "checkpoints"), keep=1), 3)
    assert files(other) == before
    assert Checkpoints(str(other)).latest("last").epochs_done == 2


@pytest.mark.parametrize("logdir", ["runs[1]", "a?b", "[!x]"])
def test_old_checkpoints_are_deleted_under_a_folder_with_glob_characters(tmp_path, logdir):
    folder = tmp_path / logdir / "checkpoints"
    train_epochs(Checkpoints(str(folder), keep=2), 4)
    assert files(folder) == ["last-3.data-00000-of-00001", "last-3.index", "last-4.data-00000-of-00001",
                             "last-4.index", "last.json"]


# --- 4. a tampered index ----------------------------------------------------------------------------------
def tamper(folder, kind="last", **changes):
    path = folder / f"{kind}.json"
    data = json.loads(path.read_text())
    data.update(changes)
    path.write_text(json.dumps(data))


@pytest.mark.parametrize("changes, message", [
    (dict(epochs_done=-5), "epochs_done=-5 is not an integer in [0, 2**63)"),
    (dict(epochs_done="3"), "epochs_done='3' is not an integer"),
    (dict(epochs_done=True), "epochs_done=True is not an integer"),
    (dict(checkpoint="../../other/checkpoints/last-2"), "is not a name last-<epochs> inside the checkpoints"),
    (dict(checkpoint="/etc/last-2"), "is not a name last-<epochs>"),
    (dict(checkpoint="best-2"), "is not a name last-<epochs>"),
    (dict(checkpoint="last-1"), "checkpoint='last-1' does not match epochs_done=2"),
    (dict(env_steps=2 ** 70), "env_steps=1180591620717411303424 is not an integer in [0, 2**63)"),
    (dict(seconds=float("nan")), "seconds=nan is not a finite number"),
    (dict(kept=["../x"]), "kept=['../x'] is not a list"),
    (dict(random_state={"sample_calls": 2 ** 70, "env": {}}), "random_state.sample_calls=1180591620717411303424"),
    (dict(random_state=[]), "random_state is not an object"),
])
def test_a_tampered_last_json_is_refused_naming_the_field(tmp_path, changes, message):
    folder = tmp_path / "checkpoints"
    train_epochs(Checkpoints(str(folder)), 2)
    tamper(folder, **changes)
    with pytest.raises(CheckpointError, match="is damaged") as caught:
        Checkpoints(str(folder)).latest("last")
    assert message in str(caught.value)


def test_a_broken_last_json_does_not_block_the_best_checkpoint(tmp_path):
    folder = tmp_path / "checkpoints"
    checkpoints = Checkpoints(str(folder))
    checkpoints.offer_best(FakeAgent(0), 12.0)
    train_epochs(checkpoints, 1)
    (folder / "last.json").write_text("{broken")
    again = Checkpoints(str(folder))
    assert again.resolve("best") == str(folder / "best-0")
    assert again.best_return == 12.0
    with pytest.raises(CheckpointError, match="unreadable"):
        again.resolve("last")


def test_play_of_best_works_with_a_broken_last_json(finished_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    (run / "checkpoints" / "last.json").write_text('{"checkpoint": "../../x", "epochs_done": -5}')
    result = run_cli("experiments.play", str(run), "--episodes", "1")
    assert result.returncode == 0, result.stderr
    assert "playing" in result.stdout


@pytest.mark.parametrize("changes, message", [
    (dict(epochs_done=-5, checkpoint="last--5"), "is not a name last-<epochs>"),
    (dict(checkpoint="../../other/checkpoints/last-3"), "inside the checkpoints folder"),
    (dict(random_state={"sample_calls": 2 ** 70, "env": {}}), "random_state.sample_calls=1180591620717411303424"),
])
def test_resume_refuses_a_tampered_last_json(finished_run, tmp_path, changes, message):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    tamper(run / "checkpoints", **changes)
    before = snapshot(run)
    assert_usage_error(run_cli("experiments.train", "--resume", str(run), "--epochs", "5"), message)
    assert snapshot(run) == before


# --- 5. what a SIGKILL leaves -----------------------------------------------------------------------------
def dead_pid():
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


def test_the_next_save_removes_what_a_killed_writer_left(tmp_path):
    folder = tmp_path / "checkpoints"
    checkpoints = Checkpoints(str(folder), keep=2)
    train_epochs(checkpoints, 2)
    # A process killed while writing the index, and one killed after a save but before the deletions.
    (folder / f"last.json.tmp{dead_pid()}").write_text("{")
    FakeAgent().save(str(folder / "last-0"))
    FakeAgent().save(str(folder / "last-7"))
    (folder / "last-8_temp").mkdir()
    (folder / "last-8_temp" / "part-00000-of-00001.index").write_text("x")
    (folder / f"best.json.tmp{os.getpid() + 10 ** 7}").write_text("{")  # a pid no process has
    (folder / "last-notes.txt").write_text("the user's own file")  # not a checkpoint's name: never touched
    train_epochs(checkpoints, 3)
    assert files(folder) == ["last-2.data-00000-of-00001", "last-2.index", "last-3.data-00000-of-00001",
                             "last-3.index", "last-notes.txt", "last.json"]


def test_a_live_writers_temporary_is_left_alone(tmp_path):
    folder = tmp_path / "checkpoints"
    checkpoints = Checkpoints(str(folder))
    train_epochs(checkpoints, 1)
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (folder / f"last.json.tmp{sleeper.pid}").write_text("{")
        assert checkpoints.remove_stale() == []
    finally:
        sleeper.kill()
        sleeper.wait()
    assert checkpoints.remove_stale() == [f"last.json.tmp{sleeper.pid}"]


def test_nothing_is_removed_when_the_index_is_damaged(tmp_path):
    folder = tmp_path / "checkpoints"
    checkpoints = Checkpoints(str(folder), keep=1)
    train_epochs(checkpoints, 1)
    FakeAgent().save(str(folder / "last-7"))
    (folder / "last.json").write_text("{")
    before = files(folder)
    assert checkpoints.remove_stale() == []
    assert files(folder) == before


def test_resume_removes_the_stale_files_before_it_trains(finished_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    folder = run / "checkpoints"
    FakeAgent().save(str(folder / "last-1"))
    (folder / f"last.json.tmp{dead_pid()}").write_text("{")
    result = run_cli("experiments.train", "--resume", str(run), "--epochs", "4")
    assert result.returncode == 0, result.stderr
    names = files(folder)
    assert not [n for n in names if n.startswith("last-1.") or ".tmp" in n], names


@pytest.mark.slow
# --- 2. one writer per run folder -------------------------------------------------------------------------
def test_resume_of_a_run_that_is_still_training_is_refused_naming_the_process(tmp_path):
    run = tmp_path / "essay-cartpole" / "r"
    proc = subprocess.Popen([sys.executable, "-m", "experiments.train", "--batch-size", "200", "--num-envs", "4",
                             "--hidden", "8", "--epochs", "100000", "--logdir", str(tmp_path), "--run-name", "r"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        while not (run / "checkpoints" / "last.json").exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run saved no checkpoint"
            time.sleep(0.05)
        # The refused resume runs in this process: the lock it meets is held by the other one.
        result = run_cli("experiments.train", "--resume", str(run), "--epochs", "200000")
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=240)
    assert_usage_error(result, f"run folder '{run}' is being written by another process (pid {proc.pid}")
    rows = (run / "progress.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == list(range(len(rows)))


def test_the_run_lock_is_reentrant_in_one_process_and_exclusive_across(tmp_path):
    from experiments.runs import RunLock

    with RunLock(str(tmp_path)):
        with RunLock(str(tmp_path)):
            pass
        other = subprocess.run([sys.executable, "-c", "import sys; from experiments.runs import RunLock; "
                                "RunLock(sys.argv[1])", str(tmp_path)], cwd=ROOT, capture_output=True, text=True)
        assert f"(pid {os.getpid()}" in other.stderr and other.returncode != 0
    free = subprocess.run([sys.executable, "-c", "import sys; from experiments.runs import RunLock; "
                           "RunLock(sys.argv[1])", str(tmp_path)], cwd=ROOT, capture_output=True, text=True)
    assert free.returncode == 0, free.stderr


# --- 3. a damaged progress.csv ----------------------------------------------------------------------------
def edit_progress(edit):
    def damage(run):
        path = run / "progress.csv"
        path.write_text(edit(path.read_text()))
    return damage


def lines_of(text):
    return text.splitlines(keepends=True)


def with_field(text, line, field, value):
    """``text`` with field ``field`` of line ``line`` (0 = the header) replaced by ``value``."""
    lines = lines_of(text)
    fields = lines[line].rstrip("\n").split(",")
    fields[field] = value
    lines[line] = ",".join(fields) + "\n"
    return "".join(lines)


PROGRESS_DAMAGES = {
    "truncated mid-row": (lambda t: t[:len("".join(lines_of(t)[:3])) + 7], "line 4 (epoch 2) is cut off"),
    "row deleted": (lambda t: "".join(lines_of(t)[:2] + lines_of(t)[3:]), "line 3 should be epoch 1 but starts"),
    "last rows deleted": (lambda t: "".join(lines_of(t)[:2]), "has 1 row(s) but the checkpoint has 3 epoch(s)"),
    "header removed": (lambda t: "".join(lines_of(t)[1:]), "line 1 is not the header"),
    "garbage row": (lambda t: "".join(lines_of(t)[:2] + ["garbage\n"] + lines_of(t)[2:]),
                    "line 3 has 1 field(s)"),
    "garbage value": (lambda t: with_field(t, 2, 3, "abc"), "line 3 (epoch 1) has return_mean"),
    "empty file": (lambda t: "", "line 1 is not the header"),
    "header cut short": (lambda t: "epoch,env_steps,traj\n" + "".join(lines_of(t)[1:]),
                         "line 1 is not the header epoch,env_steps,trajectories,return_mean... (found "
                         "'epoch,env_steps,traj'); the file is damaged"),
    "another run's rows": (lambda t: with_field(t, 3, 1, "1"), "has env_steps 1 but the checkpoint has"),
}


@pytest.mark.parametrize("case", list(PROGRESS_DAMAGES))
def test_resume_refuses_a_damaged_progress_csv(finished_run, tmp_path, case):
    edit, message = PROGRESS_DAMAGES[case]
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    edit_progress(edit)(run)
    before = snapshot(run)
    assert_usage_error(run_cli("experiments.train", "--resume", str(run), "--epochs", "4"), message)
    assert snapshot(run) == before


def test_resume_repairs_a_torn_row_after_the_checkpoint(finished_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    intact = (run / "progress.csv").read_text()
    with open(run / "progress.csv", "a") as f:
        f.write("3,1234,5,2")  # a process killed while writing epoch 3's row
    result = run_cli("experiments.train", "--resume", str(run), "--epochs", "4")
    assert result.returncode == 0, result.stderr
    rows = lines_of((run / "progress.csv").read_text())
    assert "".join(rows[:4]) == intact and len(rows) == 5 and rows[4].startswith("3,")


# --- 16. a config.json edited before --resume -------------------------------------------------------------
@pytest.mark.parametrize("field, value", [("num_envs", 5), ("lr", 0.02), ("seed", 1), ("gamma", 0.99)])
def test_resume_refuses_a_config_edited_after_the_checkpoint(finished_run, tmp_path, field, value):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    data = json.loads((run / "config.json").read_text())
    old, data[field] = data[field], value
    (run / "config.json").write_text(json.dumps(data))
    before = snapshot(run)
    assert_usage_error(run_cli("experiments.train", "--resume", str(run), "--epochs", "4"),
                       f"was edited after the checkpoint: {field} is {json.dumps(value)} there but the checkpoint "
                       f"was trained with {json.dumps(old)}")
    assert snapshot(run) == before


def test_resume_accepts_a_config_edit_that_changes_no_number(finished_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    data = json.loads((run / "config.json").read_text())
    data.update(keep_checkpoints=3, histogram_every=2)
    (run / "config.json").write_text(json.dumps(data))
    result = run_cli("experiments.train", "--resume", str(run), "--epochs", "4")
    assert result.returncode == 0, result.stderr


# --- the store's hook and the commands' wording -----------------------------------------------------------
def test_on_saved_hears_each_last_checkpoint_once_it_is_on_disk(tmp_path):
    folder = tmp_path / "checkpoints"
    heard = []

    def on_saved(epochs_done):
        heard.append((epochs_done, Checkpoints(str(folder)).latest("last").epochs_done, files(folder)))

    checkpoints = Checkpoints(str(folder), keep=1, on_saved=on_saved)
    train_epochs(checkpoints, 2)
    checkpoints.offer_best(FakeAgent(2), 1.0)  # best is not last: not heard
    assert heard == [(1, 1, ["last-1.data-00000-of-00001", "last-1.index", "last.json"]),
                     (2, 2, ["last-2.data-00000-of-00001", "last-2.index", "last.json"])]


def test_of_run_is_the_run_folders_store(tmp_path):
    from experiments.runs.run_checkpoints import of_run

    checkpoints = of_run(str(tmp_path), Config(checkpoint_every=3, keep_checkpoints=4))
    assert (checkpoints.directory, checkpoints.every, checkpoints.keep) == (str(tmp_path / "checkpoints"), 3, 4)
    assert (of_run(str(tmp_path)).every, of_run(str(tmp_path)).keep) == (1, 2)


@pytest.mark.parametrize("content, play_end, resume_end, plain_end", [
    ("{broken", "(char 1)); pass --checkpoint with a checkpoint path instead",
     "(char 1)); the run cannot be continued: move its folder away and start it again", "line 1 column 2 (char 1))"),
    ("[]", "; it is not used (pass --checkpoint with a checkpoint path instead)",
     "; it is not used (the run cannot be continued: move its folder away and start it again)",
     "expected a JSON object, got list; it is not used"),
])
def test_an_unusable_index_says_what_to_do_instead_only_to_the_commands(tmp_path, content, play_end, resume_end,
                                                                       plain_end):
    """play has --checkpoint; train --resume and sweep --resume do not, so they never name it."""
    from experiments.runs.run_checkpoints import INSTEAD, of_run

    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "last.json").write_text(content)
    for checkpoints, end in ((of_run(str(tmp_path), instead=INSTEAD), play_end), (of_run(str(tmp_path)), resume_end),
                             (Checkpoints(str(tmp_path / "checkpoints"), instead=None), plain_end)):
        with pytest.raises(CheckpointError) as caught:
            checkpoints.latest("last")
        assert str(caught.value).endswith(end), str(caught.value)


def test_after_a_nan_stop_an_unreadable_last_is_not_called_good(tmp_path):
    from blocs.errors import NumericsError
    from experiments.runs.run_checkpoints import after_numerics

    folder = tmp_path / "checkpoints"
    exc = NumericsError(3, "loss/pseudo_loss")
    assert after_numerics(Checkpoints(str(folder)), exc) == "no checkpoint was saved yet"
    train_epochs(Checkpoints(str(folder)), 2)  # FakeAgent's files are no checkpoint TensorFlow can read
    expected = f"the last checkpoint {folder / 'last-2'} holds the parameters that produced it, so it is not good"
    assert after_numerics(Checkpoints(str(folder)), exc) == expected
    (folder / "last.json").write_text("{broken")
    assert after_numerics(Checkpoints(str(folder)), exc) == "no checkpoint was saved yet"


RUN_JSON_DAMAGES = {
    "invalid JSON": ("{not json", "is not valid JSON"),
    "truncated": (None, "is not valid JSON"),
    "wrong types": ('{"sessions": 3}', "'sessions' is not a list of sessions"),
    "not an object": ("[1, 2]", "'sessions' is not a list of sessions"),
}


@pytest.mark.parametrize("case", list(RUN_JSON_DAMAGES))
def test_resume_refuses_a_damaged_run_json_and_keeps_it(finished_run, tmp_path, case):
    text, message = RUN_JSON_DAMAGES[case]
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    intact = (run / "run.json").read_text()
    (run / "run.json").write_text(intact[:len(intact) // 2] if text is None else text)
    before = snapshot(run)
    result = run_cli("experiments.train", "--resume", str(run), "--epochs", "4")
    assert_usage_error(result, "run.json")
    assert message in result.stderr and "the file is damaged, so the run is not resumed" in result.stderr
    assert snapshot(run) == before
