"""Making the run talk: an aligned console table, ``progress.csv`` and the TensorBoard event file."""
from __future__ import annotations

import csv
import io
import os
import sys
import time
from typing import Sequence

from blocs.metrics import PROGRESS_COLUMNS
from blocs.tf1 import tf, tf1

CONSOLE_COLUMNS = (  # (row key, header, width, format)
    ("epoch", "epoch", 5, "d"), ("env_steps", "env steps", 10, "d"), ("trajectories", "trajs", 5, "d"),
    ("return_mean", "ret mean", 8, ".1f"), ("return_min", "ret min", 7, ".1f"), ("return_max", "ret max", 7, ".1f"),
    ("length_mean", "len mean", 8, ".1f"), ("loss", "loss", 9, ".3f"), ("entropy", "entropy", 7, ".3f"),
    ("seconds", "seconds", 7, ".1f"),
)


class ConsolePrinter:
    """One aligned row per epoch, the same keys every epoch, under a header; a progress bar over epochs."""

    def __init__(self, total_epochs: int, first_epoch: int = 0, stream=None, progress_bar: bool = True):
        self.stream = stream if stream is not None else sys.stdout
        self.header = "  ".join(f"{head:>{width}}" for _, head, width, _ in CONSOLE_COLUMNS)
        self._bar = None
        self._write(self.header)
        self._write("-" * len(self.header))
        if progress_bar:
            from tqdm import tqdm
            self._bar = tqdm(total=total_epochs, initial=first_epoch, unit="epoch", file=sys.stderr,
                             leave=False, dynamic_ncols=True, disable=None)

    def format_row(self, row: dict) -> str:
        return "  ".join(f"{row[key]:>{width}{fmt}}" for key, _, width, fmt in CONSOLE_COLUMNS)

    def _write(self, line: str) -> None:
        if self._bar is not None:
            self._bar.clear()
        print(line, file=self.stream, flush=True)
        if self._bar is not None:
            self._bar.refresh()

    def __call__(self, row: dict, summaries: Sequence[bytes] = ()) -> None:
        self._write(self.format_row(row))
        if self._bar is not None:
            self._bar.update(1)
            self._bar.set_postfix(ret=f"{row['return_mean']:.1f}", refresh=False)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


class ProgressCsv:
    """Appends one complete row per epoch to ``progress.csv``.

    Each row goes to the file in a single ``write`` on a file opened for appending, so a crash or a signal
    never leaves half a row, and a row is on disk as soon as its epoch is logged.
    """

    def __init__(self, path: str, columns: Sequence[str] = PROGRESS_COLUMNS):
        """``columns`` for a new file; a file that has a header (a resumed run) keeps its own columns."""
        self.path = path
        new = not os.path.exists(path) or os.path.getsize(path) == 0
        self.columns = tuple(columns) if new else _header(path) or tuple(columns)
        self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        if new:
            self._write_line(self.columns)

    def _write_line(self, values) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(values)
        data = buf.getvalue().encode("utf-8")
        written = os.write(self._fd, data)
        if written != len(data):  # a full disk can take part of a row: the next resume cuts the torn line
            import errno
            raise OSError(errno.ENOSPC, f"{os.strerror(errno.ENOSPC)} (wrote {written} of {len(data)} bytes of a "
                                        f"row)", self.path)

    def __call__(self, row: dict, summaries: Sequence[bytes] = ()) -> None:
        self._write_line([_fmt(row[c]) for c in self.columns])

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _header(path: str) -> tuple:
    with open(path, encoding="utf-8", newline="") as f:
        return tuple(next(csv.reader([f.readline()]), ()))


def _fmt(value) -> str:
    return repr(value) if isinstance(value, float) else str(value)


FLUSH_SECONDS = 1.0
"""The event file is flushed after an epoch when this long has passed since the last flush, and at close: a
flush costs about as much as the rest of an epoch's logging, and TensorBoard polls far less often."""


class TensorBoardWriter:
    """The run's event file: the graph (Graphs tab), the config text table, and each epoch's summaries."""

    def __init__(self, logdir: str, graph=None, config_markdown: str | None = None, resume_step: int | None = None):
        """``resume_step``: continue a run at this epoch in a new event file of the same folder; TensorBoard
        drops anything an earlier file logged at or after that step (a session-log START event)."""
        with (graph if graph is not None else tf.Graph()).as_default():  # FileWriter refuses eager mode
            suffix = "" if resume_step is None else f".resumed-{resume_step}.{os.getpid()}.{time.time_ns()}"
            self.writer = tf1.summary.FileWriter(logdir, graph=graph, filename_suffix=suffix)
        if resume_step is not None:
            self.writer.add_session_log(tf1.SessionLog(status=tf1.SessionLog.START), resume_step)
        if config_markdown is not None:
            from blocs.summaries import text_summary
            self.writer.add_summary(text_summary("config", config_markdown), 0)
        self.flush()

    def __call__(self, row: dict, summaries: Sequence[bytes] = ()) -> None:
        for summary in summaries:
            self.writer.add_summary(summary, row["epoch"])
        if time.monotonic() - self._flushed >= FLUSH_SECONDS:
            self.flush()

    def flush(self) -> None:
        self.writer.flush()
        self._flushed = time.monotonic()

    def close(self) -> None:
        self.writer.close()
