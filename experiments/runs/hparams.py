"""TensorBoard HParams summaries of a run: its hyperparameters at the start, its final metrics at the end.

No experiment summary is written: TensorBoard's HParams dashboard then builds its table from the runs it
finds (one row per run, a column per hyperparameter and per scalar tag), so several sweeps under one log
root each keep their own columns. The final metrics are ordinary scalars under ``summary/``: after
``returns/`` in TensorBoard's list of groups, so the learning curves come before these one-point charts.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

from blocs.config import Config
from blocs.criterion import Criterion

FINAL_AVERAGE = Criterion()
"""The final moving average is the learning criterion's (its window of epochs)."""

FINAL_TAGS = ("summary/return_moving_average", "summary/return_average", "summary/env_steps", "summary/epochs",
              "summary/interrupted")
"""Scalar tags written once at the end of a run, for the HParams table (``summary/interrupted``: 1 when the
run was stopped before its last epoch, 0 when it completed)."""


def config_hparams(config: Config) -> dict:
    """Every config field as an HParams value (bool, int, float or str); layer sizes become ``"64,64"``."""
    values = {}
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        values[field.name] = ",".join(str(v) for v in value) if isinstance(value, tuple) else value
    return values


def session_start(hparams: dict, trial_id: str | None = None) -> bytes:
    from tensorboard.plugins.hparams import summary_v2

    return summary_v2.hparams_pb(hparams, trial_id=trial_id).SerializeToString()


def session_end(status: str) -> bytes:
    """``status``: success, failure or aborted.

    The proto has no status for a stopped run: an aborted one is written as running (it is not over: it
    can be continued with ``--resume``, whose end replaces it), and ``summary/interrupted`` is 1.
    """
    from tensorboard.plugins.hparams import api_pb2
    from tensorboard.plugins.hparams import summary as summary_v1

    code = {"success": api_pb2.STATUS_SUCCESS, "failure": api_pb2.STATUS_FAILURE,
            "aborted": api_pb2.STATUS_RUNNING}[status]
    return summary_v1.session_end_pb(code).SerializeToString()


def final_values(rows: Sequence[dict]) -> dict:
    """The ``FINAL_TAGS`` values of a run from its progress rows (empty if no epoch completed)."""
    if not rows:
        return {}
    returns = [row["return_mean"] for row in rows]
    return {"summary/return_moving_average": FINAL_AVERAGE.final_average(returns),
            "summary/return_average": rows[-1]["return_mean"],
            "summary/env_steps": rows[-1]["env_steps"], "summary/epochs": len(rows)}


def final_metrics(rows: Sequence[dict], interrupted: bool = False) -> list[bytes]:
    """Serialized scalar Summaries of :func:`final_values`, and ``summary/interrupted``."""
    from tensorboard.compat.proto import summary_pb2

    finals = final_values(rows)
    if finals:
        finals["summary/interrupted"] = 1.0 if interrupted else 0.0
    values = [summary_pb2.Summary.Value(tag=tag, simple_value=float(value)) for tag, value in finals.items()]
    return [summary_pb2.Summary(value=values).SerializeToString()] if values else []
