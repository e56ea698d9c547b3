"""A run learning at a glance: ``python -m experiments.play RUN_DIR --film-strip OUT.png``.

One row per recorded epoch (``videos/`` of a run trained with ``--record-every K``, see
:mod:`experiments.episodes.watch`), a few frames of its episode across the row, from the first to the last, and
on the left the epoch and the episode's return.
"""
from __future__ import annotations

import json
import os
import re

FRAMES_ACROSS = 6
FRAME_WIDTH = 150
"""Pixels of each frame's width in the strip (the recorded frames are scaled to it)."""
LABEL_WIDTH = 96
GAP = 4
STEP_HEIGHT = 13
"""Pixels of the line under each frame that says its step."""
VIDEO_NAME = re.compile(r"epoch-([0-9]+)\.json")


RECORD_FIELDS = {"epoch": int, "return": (int, float), "length": int}
"""The fields of ``videos/epoch-N.json`` a strip reads, and their types."""


def recorded_epochs(run_dir: str) -> tuple[list[dict], list[str]]:
    """The recorded episodes of ``run_dir`` with a GIF, by epoch (their ``videos/epoch-N.json`` records, each
    with ``gif``, its path, added), and one line for each record that cannot be read (which is left out)."""
    from experiments.episodes.owed import FILM_OWED
    from experiments.episodes.videos import VIDEOS_DIR, video_path

    folder = os.path.join(run_dir, VIDEOS_DIR)
    records, damaged = [], []
    for name in sorted(os.listdir(folder)) if os.path.isdir(folder) else ():
        match = VIDEO_NAME.fullmatch(name)
        gif = video_path(run_dir, int(match.group(1))) if match else None
        if gif is None or not os.path.exists(gif):
            continue
        record, problem = read_record(os.path.join(folder, name))
        if problem:
            damaged.append(f"{os.path.join(VIDEOS_DIR, name)} {problem}")
        elif record.get("film") != FILM_OWED:  # an owed film's GIF, if any, is not of this record
            records.append({**record, "gif": gif})
    return sorted(records, key=lambda record: record["epoch"]), damaged


def read_record(path: str) -> tuple[dict | None, str | None]:
    """A recorded episode's JSON record, or what is wrong with it (a folder, not UTF-8 JSON, not an object, a
    field missing or of another type)."""
    try:
        with open(path, encoding="utf-8") as f:
            record = json.load(f)
    except IsADirectoryError:
        return None, "is a folder, not a file"
    except (OSError, UnicodeDecodeError) as exc:
        return None, f"cannot be read ({getattr(exc, 'strerror', None) or type(exc).__name__})"
    except json.JSONDecodeError as exc:
        return None, f"is not JSON ({exc.msg} at line {exc.lineno})"
    if not isinstance(record, dict):
        return None, f"holds a JSON {type(record).__name__}, not an object"
    for field, kinds in RECORD_FIELDS.items():
        value = record.get(field)
        if field not in record:
            return None, f"has no {field!r}"
        if isinstance(value, bool) or not isinstance(value, kinds):
            return None, f"has {field}={value!r}, not a number"
    return record, None


def pick_steps(count: int, across: int = FRAMES_ACROSS) -> list[int]:
    """``across`` frame indices of ``count`` frames, spread evenly from the first to the last (all of them when
    there are fewer)."""
    import numpy as np

    if count <= across:
        return list(range(count))
    return [int(i) for i in np.linspace(0, count - 1, across).round()]


def row_image(record: dict, caption_height: int):
    """One row: the label (epoch, return, length), then the frames without their caption strip, each with its
    step under it."""
    import imageio.v3 as iio
    from PIL import Image, ImageDraw

    frames = iio.imread(record["gif"])
    if frames.ndim == 3:  # a GIF of one frame
        frames = frames[None]
    steps = pick_steps(len(frames))
    pictures = [Image.fromarray(frames[i][caption_height:]).convert("RGB") for i in steps]
    height = max(1, round(pictures[0].height * FRAME_WIDTH / pictures[0].width))
    row = Image.new("RGB", (LABEL_WIDTH + FRAMES_ACROSS * (FRAME_WIDTH + GAP), height + STEP_HEIGHT + GAP),
                    (255, 255, 255))
    draw = ImageDraw.Draw(row)
    label = f"epoch {record['epoch']}\nreturn {record['return']:g}\nlength {record['length']}"
    draw.multiline_text((4, max(0, height // 2 - 20)), label, fill=(0, 0, 0), spacing=4)
    for i, (step, picture) in enumerate(zip(steps, pictures)):
        left = LABEL_WIDTH + i * (FRAME_WIDTH + GAP)
        row.paste(picture.resize((FRAME_WIDTH, height), Image.BILINEAR), (left, 0))
        draw.text((left + 2, height + 1), f"step {step}", fill=(110, 110, 110))
    return row


def write_film_strip(run_dir: str, out: str) -> tuple[int, list[str]]:
    """Draw the film strip of ``run_dir`` into the PNG ``out``: (the number of rows, one line for each recorded
    episode left out because its record or its GIF cannot be read). UsageError when nothing can be drawn or
    ``out`` cannot be written (checked before anything is drawn; nothing partial is left)."""
    from PIL import Image

    from blocs.errors import UsageError
    from agents.files import write_via_temporary
    from experiments.episodes.frames import CAPTION_HEIGHT

    check_out_path(out)
    records, damaged = recorded_epochs(run_dir)
    rows = []
    for record in records:
        try:
            rows.append(row_image(record, CAPTION_HEIGHT))
        except Exception as exc:  # a damaged GIF (empty, cut short, not a GIF): left out, named
            damaged.append(f"{os.path.relpath(record['gif'], run_dir)} cannot be read as a GIF "
                           f"({type(exc).__name__})")
    if not rows:
        found = f"; {'; '.join(damaged)}" if damaged else ""
        owed = owed_note(run_dir)
        raise UsageError(f"{run_dir!r} has no recorded episode that can be drawn (videos/ holds none{found}): "
                         + (owed or "train it with --record-every K to record some"))
    strip = Image.new("RGB", (max(r.width for r in rows), sum(r.height for r in rows) + GAP), (255, 255, 255))
    top = GAP
    for row in rows:
        strip.paste(row, (0, top))
        top += row.height
    try:
        write_via_temporary(out, lambda tmp: strip.save(tmp, format="PNG"))
    except OSError as exc:
        raise UsageError(f"--film-strip {out!r}: cannot write it ({exc.strerror or exc}); nothing was written, "
                         f"choose another path or free the disk") from None
    return len(rows), damaged


def check_out_path(out: str) -> None:
    from blocs.errors import UsageError

    if os.path.splitext(out)[1].lower() != ".png":
        raise UsageError(f"--film-strip {out!r}: give a .png file name")
    if os.path.isdir(out):
        raise UsageError(f"--film-strip {out!r} is a folder; give a .png file name inside it")
    if len(os.path.basename(out)) > 255:
        raise UsageError(f"--film-strip: the file name is {len(os.path.basename(out))} characters long, more "
                         f"than a file system takes (255); choose a shorter one")
    folder = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(folder):
        raise UsageError(f"--film-strip {out!r}: folder {folder!r} does not exist")
    if not os.access(folder, os.W_OK):
        raise UsageError(f"--film-strip {out!r}: folder {folder!r} is not writable; choose another path")


def owed_note(run_dir: str) -> str | None:
    """What a strip says of the recorded episodes whose films were never written, or None when none is owed."""
    import sys

    from blocs.commands import shell_path
    from experiments.episodes.owed import epochs_text, is_owed, read_records

    owed = [epoch for epoch, record in read_records(run_dir).items() if is_owed(record)]
    if not owed:
        return None
    return (f"the recorded episode(s) of epoch(s) {epochs_text(owed)} have no film yet (they are owed): make them "
            f"with: {shell_path(sys.executable)} -m experiments.train --resume {shell_path(run_dir)}")
