"""Failures of the machine and stops by the user: one line each, exit codes as a shell reports them, nothing
lost. A full disk and a read-only folder are real: a small tmpfs mounted for the test (skipped where this
process may not mount one)."""
import errno
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time

import pytest

from tests.helpers import ROOT, assert_usage_error, run_cli, run_module, run_printed, snapshot

SMALL = ("--batch-size", "200", "--num-envs", "4", "--hidden", "8")
WAIT_LIMIT = 240  # seconds: a guard against a hung child, not a timing assertion


@pytest.fixture
def tmpfs(tmp_path):
    """A function mounting a tmpfs of ``size`` at a fresh folder and returning its path; unmounted after."""
    mounts = []

    def mount(size="4m"):
        folder = tmp_path / f"mnt{len(mounts)}"
        folder.mkdir()
        result = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                                capture_output=True, text=True)
        if result.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({result.stderr.strip()})")
        mounts.append(folder)
        return folder

    yield mount
    for folder in reversed(mounts):
        subprocess.run(["umount", "-l", str(folder)], capture_output=True)


def fill(folder):
    """Fill the filesystem of ``folder`` to the last byte."""
    with open(folder / "filler", "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\0" * 4096)
        except OSError as exc:
            assert exc.errno == errno.ENOSPC
    return folder / "filler"


def read_only(folder):
    subprocess.run(["mount", "-o", "remount,ro", str(folder)], check=True)


def rows_in(path):
    return max(len(path.read_text().splitlines()) - 1, 0) if path.exists() else 0


# --- 10. a full disk during training ----------------------------------------------------------------------
def fill_once(path, rows, folder):
    """Start a thread that fills the filesystem of ``folder`` once ``path`` has ``rows`` rows, while this thread
    trains: returned are the thread, an event that ends it early, and a list that receives the filler's path
    (or the thread's exception). Past WAIT_LIMIT it stops the training with SIGINT instead, so a run that
    never gets there fails the test rather than training on."""
    stop, outcome = threading.Event(), []

    def watch():
        try:
            deadline = time.monotonic() + WAIT_LIMIT
            while rows_in(path) < rows:
                if stop.wait(0.05):
                    return
                if time.monotonic() > deadline:
                    os.kill(os.getpid(), signal.SIGINT)
                    return
            outcome.append(fill(folder))
        except BaseException as exc:  # noqa: B902 - raised again in the test's thread
            outcome.append(exc)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread, stop, outcome


def test_a_full_disk_during_training_is_one_line_with_the_resume_command(tmpfs):
    logdir = tmpfs("8m")
    run = logdir / "essay-cartpole" / "r"
    thread, stop, outcome = fill_once(run / "progress.csv", 3, logdir)
    try:
        result = run_cli("experiments.train", *SMALL, "--epochs", "100000", "--logdir", str(logdir),
                         "--run-name", "r")
    finally:
        stop.set()
        thread.join()
    (filler,) = outcome
    if isinstance(filler, BaseException):
        raise filler
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    (line,) = [ln for ln in result.stderr.splitlines() if "error:" in ln]
    assert "No space left on device" in line and "the last complete checkpoint is" in line
    from agents.checkpoint_store import Checkpoints
    last = Checkpoints(str(run / "checkpoints")).latest("last")
    assert os.path.exists(last.prefix + ".index")
    # Free the space: the printed command continues the run from that checkpoint.
    os.remove(filler)
    resumed = run_printed(shlex.split(line.split("resume with: ", 1)[1]), "--epochs", str(last.epochs_done + 2))
    assert resumed.returncode == 0, resumed.stderr
    rows = [int(r.split(",")[0]) for r in (run / "progress.csv").read_text().splitlines()[1:]]
    assert rows == list(range(last.epochs_done + 2))


def test_a_run_started_on_a_full_disk_says_it_cannot_be_resumed(tmpfs):
    logdir = tmpfs("1m")
    (logdir / "essay-cartpole").mkdir()
    fill(logdir)
    result = run_cli("experiments.train", *SMALL, "--epochs", "2", "--logdir", str(logdir), "--run-name", "r")
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    (line,) = [ln for ln in result.stderr.splitlines() if "error:" in ln]
    assert "No space left on device" in line and "no checkpoint was written, so the run cannot be resumed" in line


def test_a_first_checkpoint_that_cannot_be_written_says_the_run_cannot_be_resumed(tmp_path, monkeypatch, capsys):
    from agents.checkpoint_store import Checkpoints
    from blocs.errors import WriteError
    from experiments import train

    def full(self, agent, kind, return_mean=None):
        raise WriteError(os.path.join(self.directory, f"{kind}-{agent.epoch}"), "No space left on device")

    monkeypatch.setattr(Checkpoints, "_save", full)
    code = train.entry([*SMALL, "--epochs", "2", "--logdir", str(tmp_path), "--run-name", "r"])
    err = capsys.readouterr().err
    assert code == 2
    (line,) = [ln for ln in err.splitlines() if "error:" in ln]
    assert "cannot write" in line and "best-0: No space left on device" in line
    assert "no checkpoint was written, so the run cannot be resumed" in line


# --- 11. a read-only run folder ---------------------------------------------------------------------------
def test_resume_of_a_read_only_run_is_one_line(finished_run, tmpfs):
    mount = tmpfs("4m")
    run = mount / "run"
    shutil.copytree(finished_run, run)
    read_only(mount)
    before = snapshot(run)
    assert_usage_error(run_cli("experiments.train", "--resume", str(run), "--epochs", "5"),
                       "cannot be written")
    assert snapshot(run) == before


# --- 12. plot's outputs -----------------------------------------------------------------------------------
def runs_to_plot(folder):
    for seed in (0, 1):
        run = folder / f"seed-{seed}"
        run.mkdir(parents=True)
        (run / "progress.csv").write_text("epoch,env_steps,return_mean\n" +
                                          "".join(f"{e},{100 * (e + 1)},{10 * e + seed}\n" for e in range(8)))
    return folder


def test_plot_refuses_a_progress_csv_that_is_not_utf8(tmp_path):
    root = runs_to_plot(tmp_path / "sweep")
    (root / "seed-1" / "progress.csv").write_bytes(b"epoch,env_steps,return_mean\n0,1,\xff\xfe\n")
    assert_usage_error(run_cli("experiments.plot", str(root), "--out", str(tmp_path / "o.png")),
                       "is not UTF-8 text (byte 0xff")
    assert not (tmp_path / "o.png").exists()


@pytest.mark.parametrize("case", ["under a file", "an existing folder"])
def test_plot_refuses_an_out_that_cannot_be_a_file(tmp_path, case):
    root = runs_to_plot(tmp_path / "sweep")
    if case == "under a file":
        (tmp_path / "a-file").write_text("x")
        out, message = tmp_path / "a-file" / "o.png", "is a file, not a folder"
    else:
        (tmp_path / "o.png").mkdir()
        out, message = tmp_path / "o.png", "is a folder; give a file name"
    assert_usage_error(run_cli("experiments.plot", str(root), "--out", str(out)), message)
    assert (tmp_path / "a-file").read_text() == "x" if case == "under a file" else os.listdir(out) == []


@pytest.mark.parametrize("case, message", [("read-only", "Read-only file system"),
                                           ("full", "No space left on device")])
def test_plot_on_a_disk_that_cannot_take_it_leaves_no_partial_file(tmp_path, tmpfs, case, message):
    root = runs_to_plot(tmp_path / "sweep")
    mount = tmpfs("1m")
    if case == "read-only":
        read_only(mount)
    else:
        fill(mount)
    before = sorted(os.listdir(mount))
    assert_usage_error(run_cli("experiments.plot", str(root), "--out", str(mount / "o.png")), message)
    assert sorted(os.listdir(mount)) == before


@pytest.mark.slow  # a recording run: its renderer is a process of its own
@pytest.mark.parametrize("case, message", [("read-only", "is not writable; choose another path"),
                                           ("full", "No space left on device")])
def test_a_film_strip_on_a_disk_that_cannot_take_it_leaves_no_partial_file(tmp_path, tmpfs, case, message):
    result = run_cli("experiments.train", *SMALL, "--epochs", "2", "--record-every", "1", "--logdir",
                     str(tmp_path), "--run-name", "r")
    assert result.returncode == 0, result.stderr
    mount = tmpfs("256k")
    read_only(mount) if case == "read-only" else fill(mount)
    before = sorted(os.listdir(mount))
    run = tmp_path / "essay-cartpole" / "r"
    assert_usage_error(run_cli("experiments.play", str(run), "--film-strip", str(mount / "strip.png")), message)
    assert sorted(os.listdir(mount)) == before


# --- 13. Ctrl-C and SIGTERM -------------------------------------------------------------------------------
def start(module, *args, ready, new_session=False):
    """Start ``module``; return once a stdout line holds ``ready`` (the process is doing its work)."""
    proc = subprocess.Popen([sys.executable, "-m", module, *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=new_session)
    deadline = time.monotonic() + WAIT_LIMIT
    for line in proc.stdout:
        if ready in line:
            return proc
        assert time.monotonic() < deadline
    raise AssertionError(proc.communicate())


def finish(proc):
    try:
        out, err = proc.communicate(timeout=WAIT_LIMIT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, err


@pytest.mark.slow
def test_ctrl_c_of_variance_is_one_line_and_leaves_no_out(tmp_path):
    out = tmp_path / "lab"
    proc = start("experiments.variance", "--train-epochs", "0", "--batches", "500", "--batch-size", "200",
                 "--num-envs", "2", "--hidden", "8", "--out", str(out), ready="measuring")
    wait_until_caught(proc, signal.SIGINT)
    time.sleep(1.0)
    masks = signal_masks(proc.pid)
    proc.send_signal(signal.SIGINT)
    code, err = finish(proc)
    assert code == 130, (err, masks)
    assert err.strip().splitlines() == ["python -m experiments.variance: interrupted; nothing was written"]
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.parametrize("env_id, code, name", [("SwallowsSigint-v0", 130, "SIGINT"),
                                                ("SwallowsSigterm-v0", 143, "SIGTERM")])
def test_a_stop_during_library_code_that_swallows_exceptions_still_stops_the_variance_lab(tmp_path, env_id,
                                                                                          code, name):
    """The env signals its own process in mid-batch and swallows what the signal raises there: the lab has
    recorded the stop in its own handler, and stops at the next batch."""
    out = tmp_path / "lab"
    result = run_module("experiments.variance", "--env", f"tests.envs:{env_id}", "--train-epochs", "0", "--batches",
                     "6", "--batch-size", "200", "--num-envs", "2", "--hidden", "8", "--estimators", "full,rtg",
                     "--out", str(out))
    assert result.returncode == code, result.stderr
    assert result.stderr.strip().splitlines()[-1] == "python -m experiments.variance: interrupted; nothing was written"
    assert not out.exists()


@pytest.mark.slow  # a whole multi-process run: the bisect and two spawned workers each import TensorFlow
def test_ctrl_c_of_bisect_is_one_line_and_ends_its_workers():
    proc = start("experiments.bisect", "--seeds", "0,1", "--workers", "2", "--batch-size", "2000",
                 "--num-envs", "4", ready="bisect on", new_session=True)
    time.sleep(4.0)  # the workers are running their first check
    children = subprocess.run(["pgrep", "-s", str(proc.pid)], capture_output=True, text=True).stdout.split()
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: the whole process group
    started = time.monotonic()
    code, err = finish(proc)
    assert code == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert [ln for ln in err.strip().splitlines() if ln] == [
        "python -m experiments.bisect: interrupted; no verdict (the checks finished so far are above)"]
    assert time.monotonic() - started < 60
    assert len(children) >= 2
    deadline = time.monotonic() + 20  # multiprocessing's resource tracker ends once its pipe closes
    while True:
        left = subprocess.run(["pgrep", "-a", "-s", str(proc.pid)], capture_output=True, text=True).stdout
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert left == ""


@pytest.mark.parametrize("gap", [0.0, 0.001, 0.02])
@pytest.mark.slow
def test_two_quick_sigints_end_with_the_resume_command(tmp_path, gap):
    run = tmp_path / "essay-cartpole" / "r"
    proc = subprocess.Popen([sys.executable, "-m", "experiments.train", *SMALL, "--epochs", "100000", "--logdir",
                             str(tmp_path), "--run-name", "r"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + WAIT_LIMIT
    while rows_in(run / "progress.csv") < 2:
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    time.sleep(gap)
    proc.send_signal(signal.SIGINT)
    code, err = finish(proc)
    assert code == 130, err
    assert "Traceback" not in err
    done = json.loads((run / "checkpoints" / "last.json").read_text())["epochs_done"]
    # The signals may land between an epoch's progress row and its checkpoint: that epoch is then not saved
    # (a resume drops its row), so at least the epoch before it is.
    assert done >= 1
    assert f"stopped by SIGINT: {done} completed epoch(s) are saved in {run}" in err
    assert any(ln.startswith("resume with: ") for ln in err.splitlines())


def test_a_second_signal_outside_training_changes_nothing():
    from experiments.cli.stopping import StopSignals

    with StopSignals() as stop:
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGINT)  # not armed: recorded, no KeyboardInterrupt
        stop.armed = True
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGINT)  # after the second: ignored
        assert stop() and stop.name == "SIGINT"


def test_the_train_command_leaves_later_stops_in_its_process_as_they_were(tmp_path):
    """After ``train.entry`` returns, a stop in the same process gives the previous handler back instead of
    ignoring the signal: otherwise every command started later from that process would ignore Ctrl-C."""
    from experiments import train
    from experiments.cli.stopping import StopSignals

    assert train.entry([*SMALL, "--epochs", "1", "--logdir", str(tmp_path), "--run-name", "r"]) == 0
    before = signal.getsignal(signal.SIGINT)
    with StopSignals() as stop:
        os.kill(os.getpid(), signal.SIGINT)
    assert stop() and signal.getsignal(signal.SIGINT) is before


def signal_masks(pid) -> dict:
    """The signal masks of a process as Linux reports them (/proc/<pid>/status), for a failing test's message."""
    with open(f"/proc/{pid}/status") as f:
        return dict(line.split()[:2] for line in f if line.startswith(("SigBlk", "SigIgn", "SigCgt", "SigPnd")))


def wait_until_caught(proc, signum, limit: float = 60.0) -> None:
    """Wait until ``proc`` has a handler for ``signum`` (Linux: the SigCgt mask of /proc/<pid>/status)."""
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        if int(signal_masks(proc.pid)["SigCgt:"], 16) & (1 << (signum - 1)):
            return
        time.sleep(0.01)
    raise AssertionError(f"no handler for signal {signum} after {limit} s")


def test_sigterm_before_training_starts_says_so():
    proc = subprocess.Popen([sys.executable, "-m", "experiments.train", *SMALL, "--epochs", "1", "--logdir",
                             "/nonexistent-never-reached"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    wait_until_caught(proc, signal.SIGTERM)  # the handler is in place; TensorFlow is still loading
    proc.send_signal(signal.SIGTERM)
    code, err = finish(proc)
    assert code == 143, err
    assert "stopped by SIGTERM before training started; nothing was trained" in err
    assert "Traceback" not in err


# --- 14. a learning rate that blows the parameters up -----------------------------------------------------
@pytest.fixture(scope="module")
def blown_up(tmp_path_factory):
    # In a process of its own: the one stderr line below also proves TensorFlow's runtime quiet, which logs the
    # failed CheckNumerics on file descriptor 2 unless the log level it read when it loaded says not to.
    logdir = tmp_path_factory.mktemp("lr")
    result = run_module("experiments.train", *SMALL, "--epochs", "5", "--lr", "3e38", "--logdir", str(logdir),
                        "--run-name", "r")
    return result, logdir / "essay-cartpole" / "r"


def test_a_blown_up_checkpoint_is_not_called_good(blown_up):
    result, run = blown_up
    assert result.returncode == 3, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert "epoch 1: NaN or Inf in policy/logits" in line
    assert f"the last checkpoint {run / 'checkpoints' / 'last-1'} holds the parameters that produced it, so it is " \
           f"not good; the best checkpoint {run / 'checkpoints' / 'best-0'}" in line
    assert line.endswith("; the policy's outputs overflowed: lower --lr, or pass --normalize-obs if the env's "
                         "observations are large")  # the hint of the logits, not of the rewards


def test_play_refuses_a_blown_up_checkpoint_in_one_line(blown_up):
    _, run = blown_up
    assert_usage_error(run_cli("experiments.play", str(run), "--checkpoint", "last", "--episodes", "1"),
                       "gives NaN or Inf in policy/logits (Inf); its policy cannot be played")
    result = run_cli("experiments.play", str(run), "--checkpoint", "best", "--episodes", "1")
    assert result.returncode == 0, result.stderr


def test_without_checks_a_blown_up_run_still_stops_with_exit_3(tmp_path):
    result = run_cli("experiments.train", *SMALL, "--epochs", "5", "--lr", "3e38", "--no-checks",
                        "--logdir", str(tmp_path), "--run-name", "r")
    assert result.returncode == 3, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert "epoch 1: NaN or Inf in policy/sampled actions (an action outside Discrete(2)" in line
    assert "AssertionError" not in result.stderr
