"""``progress.csv``: the one reader of its rows, and the integrity checks a resume runs before it appends."""
from __future__ import annotations

import csv
import io
import os
import re

from blocs import metrics
from blocs.baselines.registry import is_reference
from blocs.errors import UsageError
from agents.files import write_atomic
from blocs.metrics import PROGRESS_COLUMNS
from experiments.cli.arguments import display_path
from experiments.runs.layout import PROGRESS_FILE

COLUMN_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
"""What a column name of a header looks like (the built-in ones and every metric key)."""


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


def check_progress(run_dir: str, epochs: int, env_steps: int, columns, baseline: str = "none") -> None:
    """Refuse to continue a ``progress.csv`` that does not hold, intact, the rows of the checkpoint's epochs.

    It must start with the ``columns`` header (less columns added since the run was written:
    :func:`columns_kept`), then rows ``0 .. epochs-1`` in order, each with every column
    and numbers where numbers belong, the last of them at the checkpoint's ``env_steps``. What follows those
    rows (rows of epochs the checkpoint does not have, or a torn last line) is cut by
    :func:`keep_progress_rows`: only that can be proven to be left over. UsageError, naming the line,
    otherwise; a header of other columns (the config's ``baseline`` declaring other metrics now, another
    version's built-in columns) is named as such, not as damage.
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
    columns = columns_kept(lines, columns)
    header = ",".join(columns)
    if not lines or lines[0].rstrip("\r\n") != header:
        other = _other_header(lines, columns, baseline)
        if other:
            raise UsageError(f"{shown}: {other}")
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


def columns_kept(lines: list[str], columns) -> tuple:
    """The columns a resumed run goes on writing: the file's own header when it is ``columns`` less some of
    the columns added since older runs were written (:data:`blocs.metrics.ADDED_COLUMNS`), in the same order;
    ``columns`` otherwise (and the header is then checked against them)."""
    found = _fields(lines[0]) if lines else None
    if not found or found == list(columns):
        return tuple(columns)
    missing = set(columns) - set(found)
    if missing and missing <= metrics.ADDED_COLUMNS and found == [c for c in columns if c in found]:
        return tuple(found)
    return tuple(columns)


def _other_header(lines: list[str], columns, baseline: str) -> str | None:
    """Why line 1 is a header, but of other columns than ``columns``; None when it is no header (the file is
    damaged). A header is distinct column names starting with ``epoch``, as many as the row below it has."""
    found = _fields(lines[0]) if lines else None
    below = _fields(lines[1]) if len(lines) > 1 else found
    if not found or found[0] != "epoch" or len(set(found)) != len(found) or below is None \
            or len(below) != len(found) or not all(COLUMN_NAME.match(name) for name in found):
        return None
    return _changed_columns(found, list(columns), baseline)


def _changed_columns(found: list[str], columns: list[str], baseline: str) -> str:
    """What differs between the header ``found`` and ``columns``, and why: the built-in columns of another
    version, or the metrics of the baseline (a user's module edited, or a built-in one of another version)."""
    gone = [name for name in found if name not in columns]
    new = [name for name in columns if name not in found]
    difference = "; ".join(part for part in (
        gone and f"{', '.join(gone)} in the file but not produced now",
        new and f"{', '.join(new)} produced now but missing from the file") if part) \
        or "the same columns in another order"
    built_in = [name for name in found if name in PROGRESS_COLUMNS]
    if set(gone + new) & set(PROGRESS_COLUMNS) or built_in != list(PROGRESS_COLUMNS):
        return (f"its header is not the one this version of experiments.train writes ({difference}): the run was "
                f"started by another version (its run.json names the commit) or the header was edited, so the "
                f"run is not resumed; resume it with the version that started it, or start a new run")
    then = ", ".join(name for name in found if name not in PROGRESS_COLUMNS) or "none"
    now = ", ".join(name for name in columns if name not in PROGRESS_COLUMNS) or "none"
    head = f"its columns were written by a baseline with metric(s) {then}; baseline {baseline!r}"
    if is_reference(baseline):
        return (f"{head} now declares {now} ({difference}): the baseline's metrics changed since the run started, "
                f"so the run is not resumed; put the baseline back as it was to resume, or start a new run")
    return (f"{head} of this version records {now} ({difference}): the run was started by another version of "
            f"the project (its run.json names the commit), so the run is not resumed; resume it with that "
            f"version, or start a new run")


def _fields(line: str) -> list[str] | None:
    try:
        return next(csv.reader(io.StringIO(line.rstrip("\r\n"))))
    except (csv.Error, StopIteration):
        return None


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


def read_rows(path: str) -> list[dict]:
    """Every row of the ``progress.csv`` at ``path`` (a run folder, or the file itself), as {column: float};
    a value that is not a number stays text. UsageError naming the file when it cannot be read."""
    if os.path.isdir(path):
        path = os.path.join(path, PROGRESS_FILE)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except UnicodeDecodeError as exc:
        raise UsageError(f"{display_path(path)} is not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset "
                         f"{exc.start}); it is not a progress.csv written by experiments.train: move it away") \
            from None
    except (OSError, csv.Error) as exc:
        raise UsageError(f"cannot read {display_path(path)} ({exc})") from None
    return [{key: _number(value) for key, value in row.items()} for row in rows]


def _number(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return text


def progress_numbers(run_dir: str) -> list[dict]:
    """The ``return_mean``, ``env_steps`` and ``epoch`` of every row of a run folder's ``progress.csv``."""
    return [{"return_mean": row["return_mean"], "env_steps": int(row["env_steps"]), "epoch": int(row["epoch"])}
            for row in read_rows(run_dir)]
