"""A run's checkpoints: ``last`` (every k epochs and at a stop) and ``best`` (by batch return mean).

Each kind is a series of ``Saver`` checkpoints ``<kind>-<epochs done>`` in one folder, plus an index
``<kind>.json`` (:mod:`agents.checkpoint_index`, which checks every field it reads) naming the newest
complete one with the counters needed to resume. The index is replaced (write-then-rename) only after the
checkpoint files are written, and older checkpoints are deleted only after that, so a crash at any point
leaves the index pointing at a complete checkpoint.

Files are deleted by their exact names, never by a pattern: a checkpoint file goes only when its name
parses as ``<kind>-<n>.index`` / ``<kind>-<n>.data-...`` of this folder and the new index does not keep it.
"""
from __future__ import annotations

import json
import math
import os
import re
import shutil
from typing import Callable

import numpy as np

from agents.checkpoint_index import KINDS, CheckpointInfo, index_path, info_of, kept_names, read_index, write_index  # noqa: F401 - CheckpointInfo is part of this API
from blocs.config import RUN_SETTINGS
from blocs.errors import CheckpointError, WriteError
from blocs.tf1 import tf, tf1

CHECKPOINT_FILE = re.compile(r"((?:last|best)-(?:0|[1-9][0-9]*))(?:\.index|\.data-[0-9]+-of-[0-9]+|_temp.*)")
"""A file (or a ``Saver``'s temporary folder) belonging to one checkpoint; group 1 is its name."""
TEMPORARY_INDEX = re.compile(r"(last|best)\.json\.tmp([0-9]+)")
"""What :func:`agents.files.write_atomic` leaves of an index when its process is killed mid-write."""
class Checkpoints:
    """Saves and finds the checkpoints of one folder, ``directory``.

    ``best`` holds the parameters that sampled the batch with the highest mean return so far: the trainer
    offers each batch before its update, so the saved parameters are the ones the return was measured on.
    The methods take an :class:`agents.trainer.Trainer` (its counters, random state, ``save`` and
    ``restore``). ``on_saved(epochs_done)``, when given, is called after each ``last`` checkpoint is on disk
    (its index written, older ones pruned). ``instead`` ends the message of an index that cannot be used:
    what the reader can do instead (None: nothing).
    """

    def __init__(self, directory: str, every: int = 1, keep: int = 2, *,
                 on_saved: Callable[[int], object] | None = None, instead: str | None = None):
        self.directory = directory
        self.every = every
        self.keep = keep
        self.on_saved = on_saved
        self.instead = instead
        # Read on first use: a damaged last.json must not keep anyone from the best checkpoint, or vice versa.
        self._best_return = self._last_saved_epoch = _UNREAD

    @property
    def best_return(self) -> float | None:
        if self._best_return is _UNREAD:
            best = self.latest("best")
            self._best_return = best.return_mean if best is not None else None
        return self._best_return

    @best_return.setter
    def best_return(self, value: float | None) -> None:
        self._best_return = value

    @property
    def last_saved_epoch(self) -> int | None:
        if self._last_saved_epoch is _UNREAD:
            last = self.latest("last")
            self._last_saved_epoch = last.epochs_done if last is not None else None
        return self._last_saved_epoch

    @last_saved_epoch.setter
    def last_saved_epoch(self, value: int | None) -> None:
        self._last_saved_epoch = value

    # --- reading ------------------------------------------------------------------------------------------
    def latest(self, kind: str) -> CheckpointInfo | None:
        """The newest complete checkpoint of ``kind``, or None when there is none yet; CheckpointError
        naming the file and the field when the index is unreadable or any field is out of place."""
        data = self._read_index(kind)
        return info_of(self.directory, kind, data) if data is not None else None

    def _read_index(self, kind: str) -> dict | None:
        return read_index(self.directory, kind, self.instead)

    def resolve(self, which: str) -> str:
        """``last`` / ``best`` -> the newest checkpoint prefix of that kind; anything else is a path prefix."""
        if which in KINDS:
            info = self.latest(which)
            if info is None:
                raise CheckpointError(f"no {which!r} checkpoint in {self.directory!r}; the run saved none yet")
            return info.prefix
        return which[:-len(".index")] if which.endswith(".index") else which

    # --- writing ------------------------------------------------------------------------------------------
    def _save(self, trainer, kind: str, return_mean: float | None = None) -> CheckpointInfo:
        name = f"{kind}-{trainer.epoch}"
        try:
            os.makedirs(self.directory, exist_ok=True)
            trainer.save(os.path.join(self.directory, name))
        except (OSError, tf.errors.OpError) as exc:
            raise WriteError(os.path.join(self.directory, name), _reason(exc)) from None
        try:
            earlier = kept_names(self._read_index(kind))
        except CheckpointError:
            earlier = []
        info = {"checkpoint": name, "epochs_done": trainer.epoch, "env_steps": trainer.env_steps,
                "seconds": trainer.train_seconds, "kept": ([n for n in earlier if n != name] + [name])[-self.keep:]}
        if return_mean is not None:
            info["return_mean"] = return_mean
        if kind == "last":
            info["random_state"] = trainer.completed_state
            info["config"] = number_fields(trainer.config.to_dict())
            info["epochs_total"] = trainer.config.epochs  # which epoch was its run's last: a recorded one
        try:
            write_index(self.directory, kind, info)
        except OSError as exc:
            raise WriteError(index_path(self.directory, kind), _reason(exc)) from None
        self.remove_stale(kind)
        return self.latest(kind)

    def remove_stale(self, kind: str | None = None) -> list[str]:
        """Delete what is provably left over, and return the names deleted: the files of ``kind``'s
        checkpoints (both kinds by default) that its index does not keep, and any index temporary whose writing
        process has ended. Nothing goes when the index is missing or damaged: then nothing is proven."""
        return remove_stale(self.directory, KINDS if kind is None else (kind,))

    def save_last(self, trainer) -> CheckpointInfo:
        self.last_saved_epoch = trainer.epoch
        info = self._save(trainer, "last")
        if self.on_saved is not None:
            self.on_saved(info.epochs_done)
        return info

    def offer_best(self, trainer, return_mean: float) -> bool:
        """Save ``best`` when ``return_mean`` (of the batch the current parameters sampled) beats the best; a
        NaN or infinite return (NaN rewards, which stop training right after) is never the best."""
        if not math.isfinite(return_mean):
            return False
        if self.best_return is not None and return_mean <= self.best_return:
            return False
        self.best_return = return_mean
        self._save(trainer, "best", return_mean)
        return True

    def after_epoch(self, trainer, total_epochs: int) -> None:
        """Save ``last`` every ``every`` epochs and after the final one."""
        if trainer.epoch % self.every == 0 or trainer.epoch >= total_epochs:
            self.save_last(trainer)

    def save_last_if_behind(self, trainer) -> None:
        """At a stop: make sure ``last`` holds the last completed epoch."""
        if self.last_saved_epoch != trainer.epoch:
            self.save_last(trainer)

    def resume(self, trainer) -> CheckpointInfo:
        """Restore ``last`` into ``trainer`` with its counters (:func:`restore_last`)."""
        return restore_last(self, trainer)


def restore_last(checkpoints: Checkpoints, trainer) -> CheckpointInfo:
    """Restore ``checkpoints``' ``last`` into ``trainer`` with its counters; CheckpointError when there is none,
    or when its random state is missing or does not fit the trainer's env."""
    info = checkpoints.latest("last")
    if info is None:
        raise CheckpointError(f"no checkpoint to resume from in {checkpoints.directory!r} (last.json is missing)")
    path = index_path(checkpoints.directory, "last")
    if info.random_state is None:
        raise CheckpointError(f"checkpoint index {path!r} has no random state; it cannot be resumed exactly")
    trainer.restore(info.prefix)
    try:
        trainer.set_random_state(info.random_state)
    except (KeyError, TypeError, ValueError, OverflowError, AttributeError) as exc:
        raise CheckpointError(f"checkpoint index {path!r}: its random state does not fit this env ({exc})") from None
    trainer.epoch, trainer.env_steps, trainer.train_seconds = info.epochs_done, info.env_steps, info.seconds
    return info


def remove_stale(directory: str, kinds=KINDS) -> list[str]:
    """Delete from ``directory`` the files of ``kinds``' checkpoints that their index does not keep, and the
    index temporaries whose writing process has ended; return the names deleted. A kind whose index is
    missing or damaged keeps all its files."""
    removed = []
    try:
        names = sorted(os.listdir(directory))
    except OSError:
        return removed
    for name in names:
        temporary = TEMPORARY_INDEX.fullmatch(name)
        if temporary and not _process_alive(int(temporary.group(2))):
            removed += _remove(directory, name)
    for kind in kinds:
        try:
            data = read_index(directory, kind)
        except CheckpointError:
            continue
        if data is None:
            continue
        kept = set(data.get("kept", [])) | {data["checkpoint"]}
        for name in names:
            match = CHECKPOINT_FILE.fullmatch(name)
            if match and match.group(1).startswith(kind + "-") and match.group(1) not in kept:
                removed += _remove(directory, name)
    return removed


def _remove(directory: str, name: str) -> list[str]:
    path = os.path.join(directory, name)
    try:
        if os.path.isdir(path) and not os.path.islink(path):
            shutil.rmtree(path)
        else:
            os.remove(path)
    except FileNotFoundError:
        return []
    except OSError as exc:
        raise WriteError(path, _reason(exc)) from None
    return [name]


def numerics_verdict(checkpoints: Checkpoints, exc) -> tuple[CheckpointInfo | None, bool, CheckpointInfo | None]:
    """After a NaN/Inf stop (``exc``: a :class:`blocs.errors.NumericsError`): ``(last, last_is_good, best)``,
    ``best`` only when ``last`` is not good and ``best`` is (otherwise None); both None when unreadable.

    A checkpoint is good only if its variables are finite and its policy's outputs were: when the failing
    tensor is one of the policy's (logits, mean, the sampled actions) in the epoch right after ``last``, the
    parameters of ``last`` produced it, so ``last`` is not good, and ``best`` (whose parameters sampled a
    finite batch) is the one to use.
    """
    try:
        last = checkpoints.latest("last")
        best = checkpoints.latest("best")
    except CheckpointError:
        return None, False, None
    if last is not None and (not _finite_checkpoint(last.prefix)
                             or (str(exc.tensor).startswith("policy/") and last.epochs_done == exc.epoch)):
        return last, False, best if best is not None and _finite_checkpoint(best.prefix) else None
    return last, last is not None, None


def _finite_checkpoint(prefix: str) -> bool:
    """Whether every floating-point variable of the checkpoint at ``prefix`` is finite (False if unreadable)."""
    try:
        reader = tf1.train.NewCheckpointReader(prefix)
        for name in reader.get_variable_to_shape_map():
            value = np.asarray(reader.get_tensor(name))
            if value.dtype.kind == "f" and not np.isfinite(value).all():
                return False
    except (tf.errors.OpError, ValueError, RuntimeError):
        return False
    return True


def check_config(info: CheckpointInfo, config_dict: dict, config_path: str) -> None:
    """Refuse to resume when a field that decides the numbers differs from what ``info`` was trained with
    (the run would go on, but not as it would have without the stop)."""
    if info.config is None:
        return
    now = number_fields(config_dict)
    then = number_fields(info.config)  # a checkpoint of an older version may hold a run setting too
    changed = sorted(key for key in set(then) | set(now) if then.get(key) != now.get(key))
    if changed:
        detail = ", ".join(f"{key} is {json.dumps(now.get(key))} there but the checkpoint was trained with "
                           f"{json.dumps(info.config.get(key))}" for key in changed)
        raise CheckpointError(f"{config_path} was edited after the checkpoint: {detail}; a resumed run would not "
                              f"match the uninterrupted one, so put the value back or start a new run")


def number_fields(config_dict: dict) -> dict:
    """The config fields that decide a run's numbers: those of :class:`blocs.config.Hyperparameters` (the
    :class:`blocs.config.RunSettings` may change on resume)."""
    return {key: value for key, value in config_dict.items() if key not in RUN_SETTINGS}


def _process_alive(pid: int) -> bool:
    if pid == os.getpid():
        return False  # this process writes one index at a time, and not now
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError):  # no such process (or a pid no process can have)
        return False
    except PermissionError:
        return True  # a live process of another user: leave its file
    return True


def _reason(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    return first_line(exc)


class _Unread:
    def __repr__(self) -> str:
        return "<unread>"


_UNREAD = _Unread()


def check_checkpoint(prefix: str, variables: list) -> None:
    """Refuse a checkpoint that is missing, unreadable, or whose variables do not fit ``variables``."""
    if not os.path.isfile(prefix + ".index"):
        raise CheckpointError(f"no checkpoint at {prefix!r} ({os.path.basename(prefix)}.index is missing)")
    try:
        reader = tf1.train.NewCheckpointReader(prefix)
        shapes = reader.get_variable_to_shape_map()
    except (tf.errors.OpError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"checkpoint {prefix!r} cannot be read ({first_line(exc)}); "
                              f"it is corrupt or truncated") from None
    for variable in variables:
        name, want = variable.op.name, variable.shape.as_list()
        if name not in shapes:
            raise CheckpointError(f"checkpoint {prefix!r} has no variable {name}: it was not written by an agent "
                                  f"with this config")
        if list(shapes[name]) != want:
            raise CheckpointError(f"checkpoint {prefix!r} does not fit the config: {name} has shape "
                                  f"{list(shapes[name])} there but the config builds {want}")


def first_line(exc: BaseException) -> str:
    """The line of a TF error that says what went wrong (not the graph-execution preamble or node list)."""
    text = getattr(exc, "message", None) or str(exc)
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    noise = ("Graph execution error", "Detected at node", "File ", "Node:", "[[", "defined at")
    useful = [ln for ln in lines if not ln.startswith(noise) and "defined at (most recent" not in ln]
    return (useful or lines or [type(exc).__name__])[0]
