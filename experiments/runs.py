"""Run folders: ``<logdir>/<experiment>/<run>/`` with events, ``config.json``, ``progress.csv``, ``checkpoints/``."""
from __future__ import annotations

import csv
import dataclasses
import datetime
import io
import os

from blocs.config import Config
from blocs.errors import ConfigError, UsageError
from blocs.files import write_atomic

CONFIG_FILE = "config.json"
PROGRESS_FILE = "progress.csv"
CHECKPOINT_DIR = "checkpoints"


def default_run_name(config: Config) -> str:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return f"{stamp}-seed{config.seed}"


def create_run_dir(logdir: str, experiment: str, run_name: str) -> str:
    """Make a new, empty run folder; an existing one is never reused (``-1``, ``-2``... suffixes)."""
    parent = os.path.join(logdir, experiment)
    try:
        os.makedirs(parent, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create log folder {parent!r}: {exc.strerror}; pass a writable --logdir") from None
    candidate, suffix = run_name, 0
    while True:
        path = os.path.join(parent, candidate)
        try:
            os.mkdir(path)  # atomic: fails if another process made it first
            return path
        except FileExistsError:
            suffix += 1
            candidate = f"{run_name}-{suffix}"
        except OSError as exc:
            raise UsageError(f"cannot create run folder {path!r}: {exc.strerror}") from None


def write_config(run_dir: str, config: Config) -> str:
    """Write ``config.json`` through a temporary file and a rename, so it is never half-written."""
    path = os.path.join(run_dir, CONFIG_FILE)
    write_atomic(path, config.to_json())
    return path


def read_config(run_dir: str) -> Config:
    """The config a run folder was written with; UsageError naming the file when it is missing or bad."""
    path = os.path.join(run_dir, CONFIG_FILE)
    if not os.path.isdir(run_dir):
        raise UsageError(f"run folder {run_dir!r} does not exist; pass a folder such as tb_logs/<experiment>/<run>")
    if not os.path.isfile(path):
        raise UsageError(f"{run_dir!r} has no {CONFIG_FILE}; pass a run folder written by experiments.train")
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"cannot read {path!r} ({exc})") from None
    try:
        return Config.from_json(text)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def keep_progress_rows(run_dir: str, epochs: int) -> None:
    """Cut ``progress.csv`` back to its header and the rows of epochs ``0 .. epochs-1`` (write-then-rename).

    A run resumed from a checkpoint older than its last logged row (``checkpoint_every`` > 1, or a crash
    between the row and the checkpoint) runs those epochs again; their old rows go, so none is doubled.
    Call :func:`check_progress` first: this keeps the leading rows as they are.
    """
    path = os.path.join(run_dir, PROGRESS_FILE)
    if not os.path.exists(path):
        return
    with open(path, encoding="utf-8", newline="") as f:
        text = f.read()
    lines = text.splitlines(keepends=True)
    if not lines:
        return
    kept = [lines[0]]
    for line in lines[1:]:
        if not line.endswith("\n"):
            break  # an incomplete last row
        fields = next(csv.reader(io.StringIO(line)))
        if not fields or not fields[0].isdigit() or int(fields[0]) >= epochs:
            break
        kept.append(line)
    if len(kept) != len(lines):
        write_atomic(path, "".join(kept))


def check_progress(run_dir: str, epochs: int, env_steps: int, columns) -> None:
    """Refuse to continue a ``progress.csv`` that does not hold, intact, the rows of the checkpoint's epochs.

    It must start with the ``columns`` header, then rows ``0 .. epochs-1`` in order, each with every column
    and numbers where numbers belong, the last of them at the checkpoint's ``env_steps``. What follows those
    rows (rows of epochs the checkpoint does not have, or a torn last line) is cut by
    :func:`keep_progress_rows`: only that can be proven to be left over. UsageError, naming the line,
    otherwise.
    """
    path = os.path.join(run_dir, PROGRESS_FILE)
    shown = f"{path}"
    if not os.path.exists(path):
        if epochs == 0:
            return
        raise UsageError(f"{shown} is missing but the checkpoint has {epochs} epoch(s); the run's log cannot be "
                         f"continued (start a new run)")
    try:
        with open(path, encoding="utf-8", newline="") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"cannot read {shown} ({exc}); the run's log cannot be continued") from None
    lines = text.splitlines(keepends=True)
    header = ",".join(columns)
    if not lines or lines[0].rstrip("\r\n") != header:
        found = lines[0].rstrip("\r\n")[:60] if lines else "an empty file"
        raise UsageError(f"{shown}: line 1 is not the header {header[:40]}... (found {found!r}); the file is "
                         f"damaged, so the run is not resumed")
    for epoch in range(epochs):
        number = epoch + 2
        if number > len(lines):
            raise UsageError(f"{shown} has {len(lines) - 1} row(s) but the checkpoint has {epochs} epoch(s); rows "
                             f"are missing, so the run is not resumed")
        line = lines[number - 1]
        problem = _row_problem(line, epoch, columns)
        if problem:
            raise UsageError(f"{shown}: line {number} {problem}; the file is damaged, so the run is not resumed")
        if epoch == epochs - 1:
            steps = next(csv.reader(io.StringIO(line)))[columns.index("env_steps")]
            if int(steps) != env_steps:
                raise UsageError(f"{shown}: line {number} (epoch {epoch}) has env_steps {steps} but the checkpoint "
                                 f"has {env_steps}; the file does not belong to this checkpoint, so the run is "
                                 f"not resumed")


def check_writable(run_dir: str) -> None:
    """Refuse, before anything is written, a run folder whose files cannot be written (a read-only mount, no
    permission): the folder, its ``checkpoints/`` and ``progress.csv`` are tried for real."""
    import tempfile

    path = run_dir
    try:
        for path in (run_dir, os.path.join(run_dir, CHECKPOINT_DIR)):
            if os.path.isdir(path):
                with tempfile.TemporaryFile(dir=path):
                    pass
        path = os.path.join(run_dir, PROGRESS_FILE)
        if os.path.exists(path):
            os.close(os.open(path, os.O_WRONLY | os.O_APPEND))  # opened, nothing written
    except OSError as exc:
        raise UsageError(f"run folder {run_dir!r} cannot be written ({path}: {exc.strerror}); the run cannot "
                         f"continue there: make it writable, or copy the folder and resume the copy") from None


def _row_problem(line: str, epoch: int, columns) -> str | None:
    if not line.endswith("\n"):
        return f"(epoch {epoch}) is cut off"
    try:
        fields = next(csv.reader(io.StringIO(line)))
    except (csv.Error, StopIteration):
        return f"(epoch {epoch}) is not a CSV row"
    if len(fields) != len(columns):
        return f"has {len(fields)} field(s), not {len(columns)}"
    if fields[0] != str(epoch):
        return f"should be epoch {epoch} but starts with {fields[0][:20]!r}"
    for name, value in zip(columns, fields):
        try:
            float(value)
        except ValueError:
            return f"(epoch {epoch}) has {name}={value[:20]!r}, not a number"
    return None


def progress_numbers(run_dir: str) -> list[dict]:
    """The ``return_mean`` and ``env_steps`` of every row of a run folder's ``progress.csv``, as numbers."""
    with open(os.path.join(run_dir, PROGRESS_FILE), newline="", encoding="utf-8") as f:
        return [{"return_mean": float(row["return_mean"]), "env_steps": int(float(row["env_steps"])),
                 "epoch": int(row["epoch"])} for row in csv.DictReader(f)]


class RunLock:
    """An exclusive lock on a run folder for the whole life of its writer, so two processes never write the
    same run (a fresh training, a resume, a sweep's run).

    The lock is an ``flock`` on the folder itself: nothing is written, and it goes away with the process.
    Within one process it is re-entrant (a second ``RunLock`` of the same folder counts up), so every layer
    that writes a run folder may take it. A refusal names the other process where the system tells it
    (``/proc/locks``).
    """

    _held: dict = {}
    """realpath -> [file descriptor, count] of the folders this process holds."""

    def __init__(self, run_dir: str):
        import fcntl

        self._key = os.path.realpath(run_dir)
        held = RunLock._held.get(self._key)
        if held is not None:
            held[1] += 1
            return
        try:
            fd = os.open(run_dir, os.O_RDONLY)
        except OSError as exc:
            raise UsageError(f"cannot open run folder {run_dir!r}: {exc.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = lock_holder(fd)
            os.close(fd)
            raise UsageError(f"run folder {run_dir!r} is being written by another process{holder}; wait for it "
                             f"to end") from None
        RunLock._held[self._key] = [fd, 1]

    def release(self) -> None:
        held = RunLock._held.get(self._key) if self._key is not None else None
        self._key = None
        if held is None:
            return
        held[1] -= 1
        if held[1] == 0:
            os.close(held[0])
            for key, value in list(RunLock._held.items()):
                if value is held:
                    del RunLock._held[key]

    def __enter__(self) -> "RunLock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def lock_holder(fd: int) -> str:
    """`` (pid N: command)`` of the process holding an ``flock`` on the open folder ``fd``, from
    ``/proc/locks``; empty where the system does not say."""
    try:
        info = os.fstat(fd)
        device = f"{os.major(info.st_dev):02x}:{os.minor(info.st_dev):02x}:{info.st_ino}"
        with open("/proc/locks", encoding="ascii", errors="replace") as f:
            for line in f:
                parts = line.split()
                if len(parts) >= 6 and parts[1] == "FLOCK" and parts[5] == device:
                    pid = parts[4]
                    try:
                        with open(f"/proc/{pid}/cmdline", "rb") as g:
                            command = g.read().replace(b"\0", b" ").decode(errors="replace").strip()
                    except OSError:
                        command = ""
                    command = command if len(command) <= 80 else command[:77] + "..."
                    return f" (pid {pid}{': ' + command if command else ''})"
    except (OSError, ValueError):
        pass
    return ""


@dataclasses.dataclass(frozen=True)
class RunOutcome:
    """What one training run into a folder ended with."""

    epochs: int
    """Completed epochs (all of them are in ``progress.csv`` and the checkpoint)."""
    env_steps: int
    train_seconds: float
    interrupted: bool
    """True when Ctrl-C stopped the run; the completed epochs are kept."""
    rows: tuple
    """The progress rows of the completed epochs."""


def announce_env_module(config: Config, source: str) -> None:
    """Print, before it is imported, the module a run folder's env id makes this process import when that
    module is not an installed package (a ``config.json`` can name any module on the path, the current
    directory's included)."""
    from blocs.envs import uninstalled_module

    found = uninstalled_module(config.env_id)
    if found is not None:
        module, where = found
        print(f"note: {source} names env {config.env_id!r}: importing module {module!r} from {where}, which is "
              f"not an installed package (importing it runs its code)", flush=True)


def check_env(env_id: str) -> None:
    """Make the env once, as training does (its id, any user module, its spaces); UsageError otherwise."""
    from blocs.envs import make_vector_env

    make_vector_env(env_id, 1).close()


def build_trainer(config: Config):
    """The vector env (id and spaces checked before TensorFlow loads), then the trainer with its agent."""
    from blocs.envs import make_vector_env

    env = make_vector_env(config.env_id, config.num_envs)
    from agents.trainer import Trainer

    return Trainer(config, env=env)


def train_rows(trainer, epochs: int | None = None) -> list[dict]:
    """Train ``trainer`` in-process without any files (to ``epochs``, default the config's) and close it;
    returns the progress rows."""
    with trainer:
        return trainer.train(epochs)


def progress_columns(trainer) -> tuple:
    """``progress.csv``'s columns: the fixed ones, then the keys of the baseline's metrics, if any."""
    from blocs.logger import PROGRESS_COLUMNS

    metrics = list(trainer.agent.net.metrics) + list(trainer.agent.baseline.fed_metrics)
    return PROGRESS_COLUMNS + tuple(m.key for m in metrics if m.in_row and m.key not in PROGRESS_COLUMNS)


def train_in_folder(trainer, run_dir: str, *, stream=None, progress_bar: bool = True,
                    hparams: dict | None = None, trial_id: str | None = None, checkpoints=None,
                    resumed: bool = False, should_stop=None, command: str | None = None,
                    provenance_extra: dict | None = None) -> RunOutcome:
    """One run of ``trainer`` (an ``agents.trainer.Trainer``) into the existing folder ``run_dir``, to
    ``trainer.config.epochs``, with every file of the contract.

    Writes ``config.json`` (unless ``resumed``: then the folder's files are continued, and the event file is
    a new one whose steps continue), then trains with the console table (on ``stream``), ``progress.csv``,
    the event file and the ``last``/``best`` checkpoints (``checkpoints``: an ``agents.checkpoints.Checkpoints``,
    by default the folder's). ``should_stop`` (polled during training) stops it after the last completed
    epoch, whose ``last`` checkpoint is then saved; Ctrl-C (KeyboardInterrupt) stops it at once, and the
    epochs already checkpointed are kept (all of them with ``checkpoint_every`` 1). ``hparams``
    (name -> bool/int/float/str) adds TensorBoard HParams summaries: the values at the start, the final
    metrics at the end, grouped in the HParams table under ``trial_id`` (unique per run; by default one
    derived from the values). Other exceptions (a NumericsError among them) propagate after the same
    clean-up; the trainer is closed in every case. The folder's :class:`RunLock` is held throughout
    (UsageError, before anything is written, when another process holds it).

    Every call appends one session to the folder's ``run.json`` (:mod:`experiments.provenance`): ``command``
    (default: this process's command line), where and from what code it ran, and how it ended;
    ``provenance_extra`` adds keys to that session.
    """
    from agents.checkpoints import Checkpoints

    config = trainer.config
    if checkpoints is None:
        checkpoints = Checkpoints(os.path.join(run_dir, CHECKPOINT_DIR), config.checkpoint_every,
                                  config.keep_checkpoints)
    try:
        lock = RunLock(run_dir)  # this process may hold it already: then it counts up
    except BaseException:
        trainer.close()
        raise
    try:
        return _train_locked(trainer, run_dir, config, checkpoints, stream, progress_bar, hparams, trial_id,
                             resumed, should_stop, command, provenance_extra)
    finally:
        lock.release()


def _train_locked(trainer, run_dir, config, checkpoints, stream, progress_bar, hparams, trial_id, resumed,
                  should_stop, command, provenance_extra) -> RunOutcome:
    from blocs.logger import ConsolePrinter, ProgressCsv, TensorBoardWriter
    from experiments import provenance

    loggers = []
    try:
        session = provenance.Session(run_dir, command, **(provenance_extra or {}))
        if not resumed:
            write_config(run_dir, config)
        board = TensorBoardWriter(run_dir, graph=None if resumed else trainer.agent.graph,
                                  config_markdown=None if resumed else config.markdown_table(),
                                  resume_step=trainer.epoch if resumed else None)
        loggers.append(board)
        loggers[:0] = [ConsolePrinter(config.epochs, first_epoch=trainer.epoch, stream=stream,
                                      progress_bar=progress_bar),
                       ProgressCsv(os.path.join(run_dir, PROGRESS_FILE), progress_columns(trainer))]
    except BaseException:
        _close_all(loggers + [trainer], failing=True)
        raise
    rows: list[dict] = []
    loggers.append(lambda row, summaries=(): rows.append(row))
    earlier: list[dict] = []
    if hparams is not None:
        from experiments import hparams as hp
        board.writer.add_summary(hp.session_start(hparams, trial_id=trial_id))
        if resumed:  # the final metrics are over the whole run, not only this session's epochs
            earlier = progress_numbers(run_dir)[:trainer.epoch]
    interrupted = False
    status = "failure"
    reason = None
    failing = True
    try:
        trainer.train(callbacks=loggers, checkpoints=checkpoints, should_stop=should_stop)
        if trainer.epoch < config.epochs:  # asked to stop: bring 'last' up to the last completed epoch
            interrupted = True
            checkpoints.save_last_if_behind(trainer)
        status = "aborted" if interrupted else "success"
        failing = False
    except KeyboardInterrupt:
        interrupted = True
        status = "aborted"
        failing = False
    except BaseException as exc:
        reason = provenance.one_line(exc)
        raise
    finally:
        # While an error propagates, a second one of the clean-up (the same full disk) must not replace it.
        ending = {"success": "finished", "aborted": "stopped"}.get(status, "failed")
        closing = [_Call(lambda: session.end(ending, reason))]
        if hparams is not None:
            def final_summaries():
                every = earlier + rows
                for summary in hp.final_metrics(every, interrupted=interrupted):
                    board.writer.add_summary(summary, every[-1]["epoch"] if every else 0)
                board.writer.add_summary(hp.session_end(status))
            closing.append(_Call(final_summaries))
        _close_all(closing + loggers + [trainer], failing=failing)
    return RunOutcome(epochs=trainer.epoch, env_steps=trainer.env_steps, train_seconds=trainer.train_seconds,
                      interrupted=interrupted, rows=tuple(rows))


class _Call:
    """A clean-up step for :func:`_close_all`."""

    def __init__(self, function):
        self.close = function


def _close_all(closables, failing: bool) -> None:
    """Close each in turn, all of them; the first error is raised after, unless another one is already
    propagating (``failing``)."""
    first = None
    for each in closables:
        if hasattr(each, "close"):
            try:
                each.close()
            except Exception as exc:  # noqa: BLE001 - every logger gets its close, whatever the first did
                first = first or exc
    if first is not None and not failing:
        raise first
