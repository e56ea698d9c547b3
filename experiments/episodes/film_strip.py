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


def recorded_epochs(run_dir: str) -> list[dict]:
    """The recorded episodes of ``run_dir`` with a GIF, by epoch: their ``videos/epoch-N.json`` records,
    each with ``gif`` (its path) added."""
    from experiments.episodes.watch import VIDEOS_DIR, video_path

    folder = os.path.join(run_dir, VIDEOS_DIR)
    records = []
    for name in sorted(os.listdir(folder)) if os.path.isdir(folder) else ():
        match = VIDEO_NAME.fullmatch(name)
        gif = video_path(run_dir, int(match.group(1))) if match else None
        if gif is None or not os.path.exists(gif):
            continue
        with open(os.path.join(folder, name), encoding="utf-8") as f:
            records.append({**json.load(f), "gif": gif})
    return sorted(records, key=lambda record: record["epoch"])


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


def write_film_strip(run_dir: str, out: str) -> int:
    """Draw the film strip of ``run_dir`` into the PNG ``out``; returns the number of rows. UsageError when the
    run recorded nothing or ``out`` cannot be written (checked before anything is drawn)."""
    from PIL import Image

    from blocs.errors import UsageError
    from blocs.files import write_via_temporary
    from experiments.episodes.frames import CAPTION_HEIGHT

    check_out_path(out)
    records = recorded_epochs(run_dir)
    if not records:
        raise UsageError(f"{run_dir!r} has no recorded episodes (videos/ holds none): train it with "
                         f"--record-every K to record some")
    rows = [row_image(record, CAPTION_HEIGHT) for record in records]
    strip = Image.new("RGB", (max(r.width for r in rows), sum(r.height for r in rows) + GAP), (255, 255, 255))
    top = GAP
    for row in rows:
        strip.paste(row, (0, top))
        top += row.height
    write_via_temporary(out, lambda tmp: strip.save(tmp, format="PNG"))
    return len(rows)


def check_out_path(out: str) -> None:
    from blocs.errors import UsageError

    if os.path.splitext(out)[1].lower() != ".png":
        raise UsageError(f"--film-strip {out!r}: give a .png file name")
    folder = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(folder):
        raise UsageError(f"--film-strip {out!r}: folder {folder!r} does not exist")
    if not os.access(folder, os.W_OK):
        raise UsageError(f"--film-strip {out!r}: folder {folder!r} is not writable; choose another path")
