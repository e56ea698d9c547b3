"""A run folder's checkpoints as the commands use them: the store of ``<run>/checkpoints/`` and the wording of
what is left to use, for the console.

The store itself (:class:`agents.checkpoint_store.Checkpoints`) knows only its folder; the run-folder layout and
the flags a message may name are the commands' business, so they live here.
"""
from __future__ import annotations

import os

from experiments.runs.layout import CHECKPOINT_DIR

INSTEAD = "pass --checkpoint with a checkpoint path instead"
"""What ``play``'s message about an index that cannot be used tells the reader to do instead."""
START_AGAIN = "the run cannot be continued: move its folder away and start it again"
"""The same for a command that continues the run (``train --resume``, ``sweep --resume``), which has no
``--checkpoint`` flag."""


def of_run(run_dir: str, config=None, on_saved=None, instead: str = START_AGAIN):
    """The store of ``run_dir``'s checkpoints folder, saving ``last`` every ``config.checkpoint_every`` epochs and
    keeping ``config.keep_checkpoints`` of each kind (the store's defaults without ``config``: enough to read
    one); ``on_saved(epochs_done)`` is called after each ``last`` checkpoint is on disk; ``instead`` ends the
    message of an index that cannot be used."""
    from agents.checkpoint_store import Checkpoints

    counts = {} if config is None else {"every": config.checkpoint_every, "keep": config.keep_checkpoints}
    return Checkpoints(os.path.join(run_dir, CHECKPOINT_DIR), **counts, on_saved=on_saved, instead=instead)


def after_numerics(checkpoints, exc, show=str) -> str:
    """What is left to use after a NaN/Inf stop (``exc``: a :class:`blocs.errors.NumericsError`), as a clause;
    ``show`` formats a path (``experiments.cli.arguments.display_path`` on the console).

    Which checkpoint is still good is :func:`agents.checkpoint_store.numerics_verdict`'s answer: ``last`` is not when
    its parameters produced the NaN/Inf, and then ``best`` is offered instead when it is finite.
    """
    from agents.checkpoint_store import numerics_verdict

    last, good, best = numerics_verdict(checkpoints, exc)
    if last is None:
        return "no checkpoint was saved yet"
    if good:
        return f"the last good checkpoint is {show(last.prefix)} (after {last.epochs_done} epochs)"
    text = f"the last checkpoint {show(last.prefix)} holds the parameters that produced it, so it is not good"
    if best is not None:
        text += f"; the best checkpoint {show(best.prefix)} (after {best.epochs_done} epochs) is"
    return text
