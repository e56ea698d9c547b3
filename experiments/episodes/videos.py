"""A run's ``videos/`` folder: its name, the file of each recorded epoch, and which epochs are recorded (the
layout that the recorder, the owed films and the film strip share)."""
from __future__ import annotations

import os

VIDEOS_DIR = "videos"


def is_recorded(epoch: int, every: int, total: int) -> bool:
    """Whether epoch ``epoch`` (from 0) of a run of ``total`` epochs is recorded with ``record_every`` ``every``."""
    return every > 0 and (epoch % every == 0 or epoch == total - 1)


def video_path(run_dir: str, epoch: int, ext: str = ".gif") -> str:
    """The film (``.gif``) or record (``.json``) of epoch ``epoch`` in ``run_dir``."""
    return os.path.join(run_dir, VIDEOS_DIR, f"epoch-{epoch:05d}{ext}")
