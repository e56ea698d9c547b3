"""A sweep's progress on the terminal: runs done / running / failed, elapsed and ETA, one line per run."""
from __future__ import annotations

import sys
import time

from tqdm import tqdm

from blocs.criterion import WINDOW


def clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}" if seconds >= 3600 \
        else f"{seconds // 60}:{seconds % 60:02d}"


class Progress:
    """Runs done / running / failed, elapsed and ETA: a bar on a terminal, and one line per finished run."""

    def __init__(self, total: int, stream=None):
        self.total = total
        self.stream = stream if stream is not None else sys.stdout
        self.running: set[str] = set()
        self.stopped_by = None
        """The signal that stopped the sweep (SIGINT or SIGTERM), None while none has."""
        self.results: dict[str, dict] = {}
        self.start = time.monotonic()
        self._bar = tqdm(total=total, unit="run", file=sys.stderr, leave=False, dynamic_ncols=True, disable=None)

    @property
    def counts(self) -> tuple[int, int]:
        failed = sum(r["status"] == "failed" for r in self.results.values())
        return len(self.results) - failed, failed

    def status(self) -> str:
        done, failed = self.counts
        elapsed = time.monotonic() - self.start
        finished = len(self.results)
        eta = clock(elapsed / finished * (self.total - finished)) if finished else "?"
        return (f"{done} done, {len(self.running)} running, {failed} failed of {self.total}; "
                f"elapsed {clock(elapsed)}, ETA {eta}")

    def started(self, key: str) -> None:
        self.running.add(key)
        self.refresh()

    def kept(self, key: str, state) -> None:
        """A run finished by an earlier session of the sweep (``--resume``; ``state``: its
        :class:`~experiments.sweep_lab.state.RunState`): counted, not printed."""
        self.results[key] = {"key": key, "status": "done", "epochs": state.epochs_done,
                             "env_steps": state.env_steps, "error": None}
        self._bar.update(1)

    def finished(self, result: dict) -> None:
        if result["key"] in self.results:
            return
        self.running.discard(result["key"])
        self.results[result["key"]] = result
        self._bar.update(1)
        self._bar.clear()
        print(f"[{len(self.results)}/{self.total}] {describe(result)}  |  {self.status()}", file=self.stream,
              flush=True)
        self.refresh()

    def refresh(self) -> None:
        done, failed = self.counts
        self._bar.set_postfix_str(f"{done} done, {len(self.running)} running, {failed} failed")

    def close(self) -> None:
        self._bar.close()


def describe(result: dict) -> str:
    if result["status"] == "failed":
        return f"failed {result['key']}: {result['error']}"
    text = f"{result['status']:<4} {result['key']}: {result['epochs']} epochs, {result['env_steps']} env steps"
    if result.get("return_moving_average") is not None:
        text += (f", last return {result['return_last']:.1f}, "
                 f"last-{WINDOW} average {result['return_moving_average']:.1f}")
    if result.get("host"):
        from experiments.runs.provenance import where
        text += f", on {where(result)}"
    return text


def final_table(results: list[dict], marks: dict) -> list[str]:
    """The sweep's last table: one row per run with its epochs, its last moving average and, for a run the
    doctor has a finding for, that finding (``marks``: key -> the top finding's id, or None)."""
    if not results:
        return []
    width = max(len("run"), *(len(r["key"]) for r in results))
    lines = [f"{'run':<{width}}  {'status':<8}  {'epochs':>6}  {'last-' + str(WINDOW) + ' avg':>10}  doctor",
             "-" * (width + 44)]
    for r in results:
        average = r.get("return_moving_average")
        shown = f"{average:.1f}" if average is not None else "-"
        mark = marks.get(r["key"])
        lines.append(f"{r['key']:<{width}}  {r['status']:<8}  {r.get('epochs') or 0:>6}  {shown:>10}  "
                     f"{'! ' + mark if mark else '-'}")
    return lines
