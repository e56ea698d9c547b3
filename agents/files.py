"""Files that are never half-written: write a temporary file beside the target, then rename it over it."""
from __future__ import annotations

import os

NAME_MAX = 255
"""The longest file name most file systems take: a temporary name beside a long one is cut to fit."""


def temporary_name(folder: str, stem: str, ext: str) -> str:
    """``<folder>/.<stem>.tmp<pid><ext>``, the stem shortened so the name fits :data:`NAME_MAX`."""
    tail = f".tmp{os.getpid()}{ext}"
    return os.path.join(folder, "." + stem[:max(1, NAME_MAX - 1 - len(tail))] + tail)


def write_atomic(path: str, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and ``os.replace``: readers see old or new, never half."""
    folder, base = os.path.split(os.path.abspath(path))
    tmp = temporary_name(folder, base, "")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_via_temporary(path: str, write) -> None:
    """Call ``write(tmp)`` to make the file at a temporary path beside ``path`` (same extension), then rename it
    over ``path``; on any failure the temporary is removed, so no partial file is ever left."""
    folder, base = os.path.split(os.path.abspath(path))
    stem, ext = os.path.splitext(base)
    tmp = temporary_name(folder, stem, ext)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
