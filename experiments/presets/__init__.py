"""The named presets (``--config NAME``) and their learning targets, in :mod:`experiments.presets.catalog`."""
from experiments.presets.catalog import (PRESETS, TARGETS, Target, epoch_reaching, first_epoch_reaching,
                                         get_preset, moving_average)

__all__ = ["PRESETS", "TARGETS", "Target", "epoch_reaching", "first_epoch_reaching", "get_preset",
           "moving_average"]
