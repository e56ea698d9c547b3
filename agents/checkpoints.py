"""A run's checkpoints: ``last`` (every k epochs and at a stop) and ``best`` (by batch return mean).

Each kind is a series of ``Saver`` checkpoints ``<kind>-<epochs done>`` in one folder, plus an index
``<kind>.json`` naming the newest complete one with the counters needed to resume. The index is replaced
(write-then-rename) only after the checkpoint files are written, and older checkpoints are deleted only
after that, so a crash at any point leaves the index pointing at a complete checkpoint.
"""
from __future__ import annotations

import dataclasses
import glob
import json
import os

from blocs.errors import CheckpointError
from blocs.files import write_atomic
from blocs.tf1 import tf, tf1

KINDS = ("last", "best")


@dataclasses.dataclass(frozen=True)
class CheckpointInfo:
    """One entry of an index: where the checkpoint is and the agent counters that go with it."""

    kind: str
    prefix: str
    """The ``Saver`` path prefix (``<folder>/<kind>-<epochs_done>``)."""
    epochs_done: int
    """Epochs completed before these parameters; the next epoch to run when resuming from them."""
    env_steps: int
    seconds: float
    return_mean: float | None = None
    """For ``best``: the mean return of the batch these parameters sampled."""
    random_state: dict | None = None
    """For ``last``: the agent's random state after those epochs (sampler counter, env generators)."""


class Checkpoints:
    """Saves and finds the checkpoints of one run folder's ``checkpoints/``.

    ``best`` holds the parameters that sampled the batch with the highest mean return so far: the agent
    offers each batch before its update, so the saved parameters are the ones the return was measured on.
    """

    def __init__(self, directory: str, every: int = 1, keep: int = 2):
        self.directory = directory
        self.every = every
        self.keep = keep
        best = self.latest("best")
        self.best_return = best.return_mean if best is not None else None
        last = self.latest("last")
        self.last_saved_epoch = last.epochs_done if last is not None else None

    # --- reading ------------------------------------------------------------------------------------------
    def _index_path(self, kind: str) -> str:
        return os.path.join(self.directory, f"{kind}.json")

    def latest(self, kind: str) -> CheckpointInfo | None:
        """The newest complete checkpoint of ``kind``, or None when there is none yet."""
        path = self._index_path(kind)
        if not os.path.exists(path):
            return None
        try:
            with open(path, encoding="utf-8") as f:
                data = json.load(f)
            return CheckpointInfo(kind=kind, prefix=os.path.join(self.directory, data["checkpoint"]),
                                  epochs_done=int(data["epochs_done"]), env_steps=int(data["env_steps"]),
                                  seconds=float(data["seconds"]), return_mean=data.get("return_mean"),
                                  random_state=data.get("random_state"))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise CheckpointError(f"checkpoint index {path!r} is unreadable ({type(exc).__name__}: {exc}); "
                                  f"pass --checkpoint with a checkpoint path instead") from None

    def _kept(self, kind: str) -> list[str]:
        try:
            with open(self._index_path(kind), encoding="utf-8") as f:
                return list(json.load(f).get("kept", []))
        except (OSError, ValueError, AttributeError):
            return []

    # --- writing ------------------------------------------------------------------------------------------
    def _save(self, agent, kind: str, return_mean: float | None = None) -> CheckpointInfo:
        os.makedirs(self.directory, exist_ok=True)
        name = f"{kind}-{agent.epoch}"
        agent.save(os.path.join(self.directory, name))
        kept = [n for n in self._kept(kind) if n != name] + [name]
        dropped, kept = kept[:-self.keep], kept[-self.keep:]
        info = {"checkpoint": name, "epochs_done": agent.epoch, "env_steps": agent.env_steps,
                "seconds": agent.train_seconds, "kept": kept}
        if return_mean is not None:
            info["return_mean"] = return_mean
        if kind == "last":
            info["random_state"] = agent.completed_state
        write_atomic(self._index_path(kind), json.dumps(info, indent=2, sort_keys=True) + "\n")
        for old in dropped:
            for path in glob.glob(os.path.join(self.directory, glob.escape(old) + ".*")):
                os.remove(path)
        return self.latest(kind)

    def save_last(self, agent) -> CheckpointInfo:
        self.last_saved_epoch = agent.epoch
        return self._save(agent, "last")

    def offer_best(self, agent, return_mean: float) -> bool:
        """Save ``best`` when ``return_mean`` (of the batch the current parameters sampled) beats the best."""
        if self.best_return is not None and return_mean <= self.best_return:
            return False
        self.best_return = return_mean
        self._save(agent, "best", return_mean)
        return True

    def after_epoch(self, agent, total_epochs: int) -> None:
        """Save ``last`` every ``every`` epochs and after the final one."""
        if agent.epoch % self.every == 0 or agent.epoch >= total_epochs:
            self.save_last(agent)

    def save_last_if_behind(self, agent) -> None:
        """At a stop: make sure ``last`` holds the last completed epoch."""
        if self.last_saved_epoch != agent.epoch:
            self.save_last(agent)

    def resume(self, agent) -> CheckpointInfo:
        """Restore ``last`` into ``agent`` with its counters; CheckpointError when there is none."""
        info = self.latest("last")
        if info is None:
            raise CheckpointError(f"no checkpoint to resume from in {self.directory!r} (last.json is missing)")
        if info.random_state is None:
            raise CheckpointError(f"checkpoint index {self._index_path('last')!r} has no random state; "
                                  f"it cannot be resumed exactly")
        agent.restore(info.prefix)
        try:
            agent.set_random_state(info.random_state)
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"checkpoint index {self._index_path('last')!r}: its random state does not fit "
                                  f"this env ({exc})") from None
        agent.epoch, agent.env_steps, agent.train_seconds = info.epochs_done, info.env_steps, info.seconds
        return info

    def resolve(self, which: str) -> str:
        """``last`` / ``best`` -> the newest checkpoint prefix of that kind; anything else is a path prefix."""
        if which in KINDS:
            info = self.latest(which)
            if info is None:
                raise CheckpointError(f"no {which!r} checkpoint in {self.directory!r}; the run saved none yet")
            return info.prefix
        return which[:-len(".index")] if which.endswith(".index") else which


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
