"""One run of a sweep, trained in the calling process with its console in the run folder's ``console.log``:
what every backend runs, wherever it runs it."""
from __future__ import annotations

import os
import socket
import sys
import time
import traceback

from blocs.config import Config
from blocs.errors import UsageError
from experiments.sweep_lab.grid import RunSpec

CONSOLE_FILE = "console.log"
"""Each run's console table and any error, in its run folder (runs of a sweep do not print to the terminal)."""


def execute(spec: RunSpec, run_dir: str | None = None, resume: bool = False, on_saved=None) -> dict:
    """Train one run into ``run_dir`` (default: its folder in the sweep folder), or continue it there from
    its last checkpoint (``resume``); never raises: the result says done, interrupted or failed (and why).

    ``on_saved(epochs_done)`` is called after every ``last`` checkpoint (a Ray trial reports it to Tune).
    """
    from experiments import runs
    from experiments.runs import provenance

    started = time.monotonic()
    run_dir = run_dir or spec.run_dir
    result = {"key": spec.key, "status": "failed", "error": None, "epochs": 0, "env_steps": 0,
              "train_seconds": 0.0, "return_moving_average": None, "return_last": None,
              "host": socket.gethostname(), "ray_node_id": provenance.ray_node_id()}
    result["error"] = _folder_problem(run_dir, resume)
    lock = None
    if result["error"] is None:
        try:
            lock = runs.RunLock(run_dir)  # before console.log: a refused process writes nothing into the run
        except UsageError as exc:
            result["error"] = str(exc)
    if lock is not None:
        try:
            _logged(spec, run_dir, resume, on_saved, started, result)
        finally:
            lock.release()
    result["wall_seconds"] = time.monotonic() - started
    return result


def _logged(spec: RunSpec, run_dir: str, resume: bool, on_saved, started: float, result: dict) -> None:
    """Train with the console in the run's ``console.log``; ``result`` updated with how it ended."""
    from experiments.episodes.watch import RecordingFailed
    from experiments.runs import provenance

    with open(os.path.join(run_dir, CONSOLE_FILE), "a" if resume else "w", encoding="utf-8") as log:
        saved = _redirect_output(log)
        try:
            result.update(_train(spec, run_dir, resume, on_saved, started))
        except KeyboardInterrupt:
            result.update(status="interrupted", error="interrupted before the first epoch")
        except Exception as exc:  # one failed run must not stop the others: report it instead
            traceback.print_exc(file=sys.stdout)
            result["error"] = str(exc) if isinstance(exc, (UsageError, RecordingFailed)) else \
                f"{type(exc).__name__}: {exc}"
            if not os.path.exists(os.path.join(run_dir, provenance.RUN_FILE)):  # it failed before training began:
                # say so in run.json too (a damaged one, which failed the run, is left as it is)
                provenance.Session(run_dir, spec.command or None, sweep_run=spec.key).end(
                    "failed", provenance.one_line(exc))
        finally:
            sys.stdout.flush()
            _restore_output(saved)


def unreported(key: str, status: str, error: str, **extra) -> dict:
    """The result of a run whose own :func:`execute` gave none (its process died, Ray lost it, Ctrl-C came
    before it began): nothing trained, as far as the sweep knows."""
    return {"key": key, "status": status, "epochs": 0, "env_steps": 0, "error": error, **extra}


def _folder_problem(run_dir: str, resume: bool) -> str | None:
    """Make a new run's folder; None, or why the run cannot go into ``run_dir``."""
    if resume:
        return None if os.path.isdir(run_dir) else f"run folder {run_dir} to continue is missing"
    os.makedirs(os.path.dirname(run_dir), exist_ok=True)
    try:
        os.mkdir(run_dir)
    except FileExistsError:
        return f"run folder {run_dir} exists already; it is not overwritten"
    return None


def _train(spec: RunSpec, run_dir: str, resume: bool, on_saved, started: float) -> dict:
    """The run's training under its lock, from its start or from its last checkpoint; its numbers."""
    from experiments import runs
    from experiments.runs import hparams

    config = Config.from_dict(spec.config)
    with runs.RunLock(run_dir):
        if resume:  # the one resume path, as experiments.train --resume takes it
            resumed = runs.resume_trainer(run_dir, config, on_saved=on_saved)
            trainer, checkpoints = resumed.trainer, resumed.checkpoints
            print(f"continued after epoch {resumed.epochs_done - 1}", flush=True)
        else:
            trainer = runs.build_trainer(config)
            checkpoints = runs.of_run(run_dir, config, on_saved)
        outcome = runs.train_in_folder(trainer, run_dir, checkpoints=checkpoints, resumed=resume, reporting=(
            runs.Reporting(stream=sys.stdout, progress_bar=False, hparams=spec.hparams, trial_id=spec.key,
                           command=spec.command or None, provenance_extra={
                               "sweep_run": spec.key, "setup_seconds": round(time.monotonic() - started, 3)})))
    final = hparams.final_values(runs.progress_numbers(run_dir) if resume else outcome.rows)
    return {"status": "interrupted" if outcome.interrupted else "done", "epochs": outcome.epochs,
            "env_steps": outcome.env_steps, "train_seconds": outcome.train_seconds,
            "return_moving_average": final.get("summary/return_moving_average"),
            "return_last": final.get("summary/return_average")}


def _redirect_output(log):
    """Point this process's stdout and stderr (Python's and the C++ libraries') at ``log``."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = (os.dup(1), os.dup(2), sys.stdout, sys.stderr)
    os.dup2(log.fileno(), 1)
    os.dup2(log.fileno(), 2)
    sys.stdout = sys.stderr = log
    return saved


def _restore_output(saved) -> None:
    out, err, sys.stdout, sys.stderr = saved
    os.dup2(out, 1)
    os.dup2(err, 2)
    os.close(out)
    os.close(err)
