"""Building a run's trainer and training it into its folder, with every file of the run-folder contract."""
from __future__ import annotations

import dataclasses
import os

from blocs.config import Config
from experiments.runs.layout import CHECKPOINT_DIR, PROGRESS_FILE, write_config
from experiments.runs.lock import RunLock
from experiments.runs.progress import progress_numbers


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
    """Print, before it is imported, the module a run folder's env id (or baseline) makes this process import
    when that module is not an installed package (a ``config.json`` can name any module on the path, the current
    directory's included)."""
    from blocs.envs import uninstalled_module

    from blocs.baselines.registry import is_reference

    for kind, name in (("env", config.env_id), ("baseline", config.baseline)):
        found = uninstalled_module(name) if kind == "env" or is_reference(name) else None
        if found is not None:
            module, where = found
            print(f"note: {source} names {kind} {name!r}: importing module {module!r} from {where}, which is "
                  f"not an installed package (importing it runs its code)", flush=True)


def check_env(env_id: str) -> None:
    """Make the env once and reset it, as training does (its id, any user module, its spaces, its ``reset()``);
    UsageError otherwise."""
    from blocs.envs import check_env as make_and_reset

    make_and_reset(env_id)


def build_trainer(config: Config, first_reset: bool = True):
    """The vector env (id, spaces and the networks' sizes checked before TensorFlow loads), then the trainer with
    its agent, then (``first_reset``) the first epoch's env reset (:meth:`agents.trainer.Trainer.first_reset`): an
    env whose reset fails is refused before anything is written. The trainer is closed when one of them fails."""
    from blocs.envs import check_spaces, make_vector_env
    from blocs.sizes import check_network_sizes

    env = make_vector_env(config.env_id, config.num_envs)
    try:  # the spaces and the networks' sizes, in a second: TensorFlow is not imported yet
        check_spaces(env.single_observation_space, env.single_action_space, config.env_id)
        check_network_sizes(config, env.single_observation_space, env.single_action_space)
    except BaseException:
        env.close()
        raise
    from agents.trainer import Trainer

    trainer = Trainer(config, env=env)
    if first_reset:
        try:
            trainer.first_reset()
        except BaseException:
            trainer.close()
            raise
    return trainer


def train_rows(trainer, epochs: int | None = None) -> list[dict]:
    """Train ``trainer`` in-process without any files (to ``epochs``, default the config's) and close it;
    returns the progress rows."""
    with trainer:
        return trainer.train(epochs)


def progress_columns(trainer) -> tuple:
    """``progress.csv``'s columns: the fixed ones, then the keys of the baseline's metrics, if any."""
    from blocs.metrics import PROGRESS_COLUMNS

    metrics = list(trainer.agent.net.metrics) + list(trainer.agent.baseline.fed_metrics)
    return PROGRESS_COLUMNS + tuple(m.key for m in metrics if m.in_row and m.key not in PROGRESS_COLUMNS)


@dataclasses.dataclass(frozen=True)
class Reporting:
    """How a run into a folder shows itself, besides its files."""

    stream: object = None
    """Where the console table goes (default: stdout)."""
    progress_bar: bool = True
    hparams: dict | None = None
    """name -> bool/int/float/str: TensorBoard HParams summaries, the values at the start and the final
    metrics at the end, grouped in the HParams table under ``trial_id`` (unique per run; by default one
    derived from the values). None: no HParams summaries."""
    trial_id: str | None = None
    command: str | None = None
    """The command recorded in ``run.json`` (default: this process's command line)."""
    provenance_extra: dict | None = None
    """Keys added to this session of ``run.json``."""


def train_in_folder(trainer, run_dir: str, *, checkpoints, resumed: bool = False, should_stop=None,
                    reporting: Reporting = Reporting(), watcher=None) -> RunOutcome:
    """One run of ``trainer`` (an ``agents.trainer.Trainer``) into the existing folder ``run_dir``, to
    ``trainer.config.epochs``, with every file of the contract.

    Writes ``config.json`` (unless ``resumed``: then the folder's files are continued, and the event file is a
    new one whose steps continue), then trains with the console table, ``progress.csv``, the event file and the
    ``last``/``best`` checkpoints (``checkpoints``: the folder's ``agents.checkpoint_store.Checkpoints``, built
    by the caller, :func:`~experiments.runs.of_run` or a resume's). ``should_stop`` (polled during training)
    stops it after the last completed epoch, whose ``last`` checkpoint is then saved; Ctrl-C (KeyboardInterrupt)
    stops it at once, and the epochs already checkpointed are kept (all of them with ``checkpoint_every`` 1).
    Other exceptions (a NumericsError among them) propagate after the same clean-up; the trainer is closed in
    every case. The caller holds the folder's :class:`RunLock` from before it creates or reads the folder (the
    command that opens a run owns its lock and its checkpoints; this function only trains). Every call appends
    one session to the folder's ``run.json`` (:mod:`experiments.runs.provenance`).
    With ``record_every`` on, the recorded episodes go to ``videos/`` and the event file
    (:mod:`experiments.episodes.watch`); ``watcher`` is one started earlier (default: started here), and an env
    that cannot render is refused (UsageError) before the first epoch.
    """
    if not RunLock.holds(run_dir):
        trainer.close()
        raise RuntimeError(f"train_in_folder({run_dir!r}): the caller takes the folder's RunLock first")
    loggers, board, session = _open_loggers(trainer, run_dir, resumed, reporting, watcher)
    return _train_logged(trainer, run_dir, checkpoints, should_stop, resumed, reporting, loggers, board, session)


def _recorder(loggers):
    """The run's :class:`~experiments.episodes.watch.Watcher` among ``loggers``, or None."""
    from experiments.episodes.watch import Watcher

    return next((each for each in loggers if isinstance(each, Watcher)), None)


def _stopping(should_stop, recorder):
    """What the training polls: the caller's ``should_stop``, and a recording that failed (the run then stops
    after the epoch it failed in)."""
    if recorder is None:
        return should_stop
    return lambda: recorder.stop_asked() or (should_stop is not None and should_stop())


def _ended_early(trainer, checkpoints, recorder) -> bool:
    """After the training returned: True when it was asked to stop, with ``last`` brought up to the last
    completed epoch; a recording that failed is raised then, so that ``progress.csv`` and ``last`` agree."""
    if trainer.epoch >= trainer.config.epochs and (recorder is None or recorder.failure is None):
        return False
    checkpoints.save_last_if_behind(trainer)
    if recorder is not None and recorder.failure is not None:
        raise recorder.failure
    return True


def _open_loggers(trainer, run_dir: str, resumed: bool, reporting: Reporting, watcher) -> tuple:
    """The run's session of ``run.json``, ``config.json`` (a new run), and its loggers: the console table,
    ``progress.csv``, the recorder of episodes (if on; closed before the event file it writes to), the event
    file. Closes the trainer and what was opened when one of them fails (the session then ends as failed)."""
    from experiments.runs.logger import ConsolePrinter, ProgressCsv, TensorBoardWriter
    from experiments.runs import provenance
    from experiments.episodes.watch import start_watcher

    config = trainer.config
    loggers, session = [], None
    try:
        if watcher is None:
            watcher = start_watcher(config)
        if watcher is not None:
            loggers.append(watcher)
            watcher.wait_ready()  # an env that cannot render: one line, before anything is written
        session = provenance.Session(run_dir, reporting.command, **(reporting.provenance_extra or {}))
        if not resumed:
            write_config(run_dir, config)
        board = TensorBoardWriter(run_dir, graph=None if resumed else trainer.agent.graph,
                                  config_markdown=None if resumed else config.markdown_table(),
                                  resume_step=trainer.epoch if resumed else None)
        loggers = [ConsolePrinter(config.epochs, first_epoch=trainer.epoch, stream=reporting.stream,
                                  progress_bar=reporting.progress_bar),
                   ProgressCsv(os.path.join(run_dir, PROGRESS_FILE), progress_columns(trainer))] + loggers + [board]
        if watcher is not None:
            watcher.attach(trainer, run_dir, board.writer, os.path.join(run_dir, CHECKPOINT_DIR))
    except BaseException as exc:  # filming what a resume owes may fail once the session is in run.json
        how = ("stopped", None) if isinstance(exc, KeyboardInterrupt) else ("failed", provenance.one_line(exc))
        ending = [] if session is None else [lambda: session.end(*how)]
        _close_all(ending + _closers(loggers + [trainer]), failing=True)
        raise
    return loggers, board, session


def _train_logged(trainer, run_dir, checkpoints, should_stop, resumed, reporting, loggers, board,
                  session) -> RunOutcome:
    """Train with the open loggers; close everything, whatever happens, recording how the run ended."""
    from experiments.runs import hparams as hp
    from experiments.runs import provenance

    rows: list[dict] = []
    loggers = loggers + [lambda row, summaries=(): rows.append(row)]
    earlier: list[dict] = []
    if reporting.hparams is not None:
        board.writer.add_summary(hp.session_start(reporting.hparams, trial_id=reporting.trial_id))
        if resumed:  # the final metrics are over the whole run, not only this session's epochs
            earlier = progress_numbers(run_dir)[:trainer.epoch]
    interrupted, status, reason, failing = False, "failure", None, True
    recorder = _recorder(loggers)
    try:
        trainer.train(callbacks=loggers, checkpoints=checkpoints, should_stop=_stopping(should_stop, recorder))
        interrupted = _ended_early(trainer, checkpoints, recorder)
        status, failing = ("aborted" if interrupted else "success"), False
    except KeyboardInterrupt:
        interrupted, status, failing = True, "aborted", False
    except BaseException as exc:
        reason = provenance.one_line(exc)
        if saves_after(exc) and trainer.intact:  # as a stop by signal does: 'last' at the last completed epoch
            try:
                checkpoints.save_last_if_behind(trainer)
            except Exception:  # noqa: BLE001 - the first error is the one to report
                pass
        raise
    finally:
        # While an error propagates, a second one of the clean-up (the same full disk) must not replace it.
        ending = {"success": "finished", "aborted": "stopped"}.get(status, "failed")
        closing = [lambda: session.end(ending, reason)]
        if reporting.hparams is not None:
            def final_summaries():
                every = earlier + rows
                for summary in hp.final_metrics(every, interrupted=interrupted):
                    board.writer.add_summary(summary, every[-1]["epoch"] if every else 0)
                board.writer.add_summary(hp.session_end(status))
            closing.append(final_summaries)
        _close_all(closing + _closers(loggers + [trainer]), failing=failing)
    return RunOutcome(epochs=trainer.epoch, env_steps=trainer.env_steps, train_seconds=trainer.train_seconds,
                      interrupted=interrupted, rows=tuple(rows))


def saves_after(exc: BaseException) -> bool:
    """Whether a run stopped by ``exc`` saves its completed epochs (when its variables are still theirs): any
    error but a NaN/Inf (whose checkpoints :func:`after_numerics` judges) and a file that cannot be written."""
    from blocs.errors import NumericsError, WriteError

    return isinstance(exc, Exception) and not isinstance(exc, (NumericsError, WriteError, OSError))


def _closers(objects) -> list:
    """The ``close`` of each of ``objects`` that has one (a logger may be a plain function)."""
    return [each.close for each in objects if hasattr(each, "close")]


def _close_all(closers, failing: bool) -> None:
    """Call each clean-up in turn, all of them; the first error is raised after, unless another one is already
    propagating (``failing``), which a second error of the clean-up (the same full disk) must not replace.
    (``contextlib.ExitStack`` would raise the last error of the clean-up instead of the first, and replace the
    propagating one.)"""
    first = None
    for close in closers:
        try:
            close()
        except Exception as exc:  # noqa: BLE001 - every logger gets its close, whatever the first did
            first = first or exc
    if first is not None and not failing:
        raise first
