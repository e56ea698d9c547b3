"""The index of one kind of checkpoint: ``<kind>.json`` in the checkpoints folder, read, checked and written.

An index names the newest complete checkpoint of its kind with the counters needed to resume, and the names
of the checkpoints it keeps. Every field is checked when it is read (types, ranges, names inside the
folder), so a tampered or damaged index is refused in one line instead of steering a resume or a restore.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import re

from blocs.errors import CheckpointError
from agents.files import write_atomic

KINDS = ("last", "best")
INT64_MAX = 2 ** 63 - 1
CHECKPOINT_NAME = re.compile(r"(last|best)-(0|[1-9][0-9]*)")
"""The name of a checkpoint (its ``Saver`` prefix inside the folder): ``<kind>-<epochs done>``."""


@dataclasses.dataclass(frozen=True)
class CheckpointInfo:
    """One entry of an index: where the checkpoint is and the trainer's counters that go with it."""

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
    """For ``last``: the trainer's random state after those epochs (sampler counter, env generators)."""
    config: dict | None = None
    """For ``last``: the config fields that decide the numbers, as the checkpoint was trained with them
    (None in indexes written before they were recorded)."""
    epochs_total: int | None = None
    """For ``last``: the total of epochs the run was training toward when it saved the checkpoint (a resume
    may raise it; None in indexes written before it was recorded)."""


def index_path(directory: str, kind: str) -> str:
    return os.path.join(directory, f"{kind}.json")


def read_index(directory: str, kind: str, instead: str | None = None) -> dict | None:
    """The checked content of ``directory``'s ``<kind>.json``, or None when there is none yet; CheckpointError
    naming the file and the field when it is unreadable or any field is out of place (``instead``, when given,
    ends that message: what the reader can do instead)."""
    path = index_path(directory, kind)
    if not os.path.exists(path):
        return None
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"checkpoint index {path!r} is unreadable ({type(exc).__name__}: {exc})"
                              + (f"; {instead}" if instead else "")) from None
    problem = index_problem(kind, data)
    if problem:
        raise CheckpointError(f"checkpoint index {path!r} is damaged: {problem}; it is not used"
                              + (f" ({instead})" if instead else ""))
    return data


def info_of(directory: str, kind: str, data: dict) -> CheckpointInfo:
    """The :class:`CheckpointInfo` of a checked index's content ``data``."""
    return CheckpointInfo(kind=kind, prefix=os.path.join(directory, data["checkpoint"]),
                          epochs_done=data["epochs_done"], env_steps=data["env_steps"],
                          seconds=float(data["seconds"]), return_mean=data.get("return_mean"),
                          random_state=data.get("random_state"), config=data.get("config"),
                          epochs_total=data.get("epochs_total"))


def kept_names(data: dict | None) -> list[str]:
    """The checkpoint names a checked index keeps (its own checkpoint among them); none without an index."""
    if data is None:
        return []
    return list(data.get("kept", [data["checkpoint"]]))


def write_index(directory: str, kind: str, data: dict) -> None:
    """Replace ``<kind>.json`` by ``data`` (write-then-rename: readers see the old index or the new one)."""
    write_atomic(index_path(directory, kind), json.dumps(data, indent=2, sort_keys=True) + "\n")


def index_problem(kind: str, data) -> str | None:
    """What is wrong with the content of a ``<kind>.json`` index, or None when every field is in place."""
    if not isinstance(data, dict):
        return f"expected a JSON object, got {type(data).__name__}"
    name = data.get("checkpoint")
    if not isinstance(name, str) or not CHECKPOINT_NAME.fullmatch(name) or not name.startswith(kind + "-"):
        return f"checkpoint={name!r} is not a name {kind}-<epochs> inside the checkpoints folder"
    for field in ("epochs_done", "env_steps"):
        value = data.get(field)
        if not _is_int(value) or not 0 <= value <= INT64_MAX:
            return f"{field}={value!r} is not an integer in [0, 2**63)"
    if name != f"{kind}-{data['epochs_done']}":
        return f"checkpoint={name!r} does not match epochs_done={data['epochs_done']}"
    seconds = data.get("seconds")
    if not _is_number(seconds) or not math.isfinite(seconds) or seconds < 0:
        return f"seconds={seconds!r} is not a finite number >= 0"
    kept = data.get("kept", [name])
    if not isinstance(kept, list) or not all(isinstance(n, str) and CHECKPOINT_NAME.fullmatch(n)
                                             and n.startswith(kind + "-") for n in kept):
        return f"kept={kept!r} is not a list of {kind}-<epochs> names"
    if kind == "best" or "return_mean" in data:
        value = data.get("return_mean")
        if not _is_number(value) or not math.isfinite(value):
            return f"return_mean={value!r} is not a finite number"
    return _state_problem(data)


def _state_problem(data: dict) -> str | None:
    """What is wrong with an index's ``random_state``, ``config`` and ``epochs_total`` (all optional), or
    None."""
    if "random_state" in data:
        state = data["random_state"]
        if not isinstance(state, dict) or "env" not in state:
            return "random_state is not an object with sample_calls and env"
        calls = state.get("sample_calls")
        if not _is_int(calls) or not 0 <= calls <= INT64_MAX:
            return f"random_state.sample_calls={calls!r} is not an integer in [0, 2**63)"
    if "config" in data and not isinstance(data["config"], dict):
        return "config is not an object"
    if "epochs_total" in data:
        total = data["epochs_total"]
        if not _is_int(total) or not data["epochs_done"] <= total <= INT64_MAX:
            return f"epochs_total={total!r} is not an integer in [epochs_done, 2**63)"
    return None


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
