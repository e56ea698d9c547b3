"""A user's baseline (``--baseline package.module:factory``) behind a guard: every hook it implements is
called through :class:`GuardedBaseline`, which turns an exception (or ``sys.exit``) of the user's code, and a
result that breaks the hook's promise, into one :class:`blocs.errors.UserCodeError` naming the baseline, the
hook and the promise. Built-in baselines are not wrapped: their numbers are the project's."""
from __future__ import annotations

import dataclasses
import numbers

import numpy as np

from blocs.baselines.base import Baseline
from blocs.errors import USER_ERRORS, UserCodeError, message_line, user_failure
from blocs.metrics import BASELINE_METRICS, BATCH_METRICS, GRAPH_METRICS, PROGRESS_COLUMNS, Metric


def builtin_keys() -> dict:
    """{key: Metric} a user's metric must not take over (the baselines' shared ones excepted)."""
    keys = {key: None for key in PROGRESS_COLUMNS}
    keys.update({m.key: m for m in BATCH_METRICS + GRAPH_METRICS})
    for m in BASELINE_METRICS:
        keys.pop(m.key, None)
    return keys


class GuardedBaseline(Baseline):
    """``inner`` with every hook checked; ``who`` names it in messages (``baseline 'mod:factory'``)."""

    def __init__(self, inner: Baseline, who: str):
        self.inner, self.who = inner, who
        self.name = inner.name
        self.leave_one_out, self.acts_on_gradient = inner.leave_one_out, inner.acts_on_gradient
        self.fed_metrics = self._checked_metrics(inner.fed_metrics)

    def __getattr__(self, attr):  # the user's own attributes (a value net, a statistic) stay reachable
        return getattr(self.__dict__["inner"], attr)

    def _checked_metrics(self, metrics) -> tuple:
        metrics = tuple(metrics)
        shadowed = builtin_keys()
        for m in metrics:
            if not isinstance(m, Metric):
                raise UserCodeError(f"{self.who}: fed_metrics holds {m!r} ({type(m).__name__}), not a "
                                    f"blocs.metrics.Metric")
            if m.key in shadowed and shadowed[m.key] != m:
                raise UserCodeError(f"{self.who}: metric key {m.key!r} is a built-in column; give the "
                                    f"baseline's metric another key")
        return metrics

    def _call(self, hook: str, *args):
        """The user's ``hook`` with ``args``, its arrays (and the batch's) read-only: a hook that writes into
        them in place would change what the project computes next (the loss, the metrics, the lab's other
        estimators)."""
        try:
            return getattr(self.inner, hook)(*(read_only(arg) for arg in args))
        except UserCodeError:
            raise
        except ValueError as exc:
            if "read-only" not in str(exc):
                raise user_failure(self.who, f"{hook}()", exc) from None
            raise UserCodeError(f"{self.who}: {hook}() modified the batch or an array it was given in place "
                                f"({message_line(exc)}); a baseline must copy what it changes (w = raw - b, "
                                f"not raw -= b)") from None
        except USER_ERRORS as exc:  # noqa: BLE001 - the user's failure, named (a stop by signal goes through)
            raise user_failure(self.who, f"{hook}()", exc) from None

    def policy_gradients(self, graph):
        return self._call("policy_gradients", graph)

    def build(self, graph) -> None:
        self._call("build", graph)

    def graph_metrics(self) -> dict:
        return self._call("graph_metrics")

    def histograms(self) -> dict:
        return self._call("histograms")

    def start(self, session) -> None:
        self._call("start", session)

    def weights(self, raw: np.ndarray, batch) -> np.ndarray:
        out = self._call("weights", raw, batch)
        if not isinstance(out, np.ndarray):
            raise UserCodeError(f"{self.who}: weights() returned {_kind(out)}, expected a numpy array of shape "
                                f"{_shape(raw.shape)} (one weight per step of the padded batch)")
        if out.shape != raw.shape:
            raise UserCodeError(f"{self.who}: weights() returned shape {_shape(out.shape)}, expected "
                                f"{_shape(raw.shape)} (one weight per step of the padded batch)")
        if not np.issubdtype(out.dtype, np.number) or np.issubdtype(out.dtype, np.complexfloating):
            raise UserCodeError(f"{self.who}: weights() returned an array of {out.dtype}, expected real numbers")
        real = np.asarray(batch.mask) > 0
        if not np.all(np.isfinite(out[real])) and np.all(np.isfinite(raw[real])):
            raise UserCodeError(f"{self.who}: weights() returned NaN or Inf at "
                                f"{int(np.count_nonzero(~np.isfinite(out[real])))} real step(s) of finite "
                                f"returns; a baseline must return finite weights")
        padded = np.count_nonzero(out[~real] != 0)  # NaN included
        if padded:
            raise UserCodeError(f"{self.who}: weights() returned {padded} non-zero (or NaN) weight(s) on the "
                                f"padding, where batch.mask is 0; a baseline must keep the padding 0 (multiply "
                                f"what it subtracts by batch.mask)")
        return out

    def batch_metrics(self, raw: np.ndarray, weights: np.ndarray, batch) -> dict:
        out = self._call("batch_metrics", raw, weights, batch)
        if not isinstance(out, dict):
            raise UserCodeError(f"{self.who}: batch_metrics() returned {_kind(out)}, expected a dict "
                                f"{{Metric: number}}")
        declared = set(self.fed_metrics)
        for key, value in out.items():
            if key not in declared:
                raise UserCodeError(f"{self.who}: batch_metrics() returned key {key!r}, which is not one of its "
                                    f"fed_metrics; declare it there (a blocs.metrics.Metric)")
            if isinstance(value, bool) or not isinstance(value, numbers.Real) and not (
                    isinstance(value, np.ndarray) and value.shape == () and np.issubdtype(value.dtype, np.number)):
                raise UserCodeError(f"{self.who}: batch_metrics() returned {_kind(value)} for {key.key!r}, "
                                    f"expected a number")
        missing = [m.key for m in self.fed_metrics if m not in out]
        if missing:
            raise UserCodeError(f"{self.who}: batch_metrics() did not return its declared metric(s) "
                                f"{', '.join(missing)}; return every metric of fed_metrics each epoch")
        return out

    def feed_placeholders(self) -> tuple:
        return tuple(self._call("feed_placeholders"))

    def feed(self, batch) -> dict:
        return self._call("feed", batch)

    def after_update(self, batch) -> None:
        self._call("after_update", batch)


def read_only(value):
    """``value`` as a hook is handed it: a numpy array as a read-only view, a batch (a dataclass of arrays)
    with every array so; anything else as it is."""
    if isinstance(value, np.ndarray):
        view = value.view()
        view.flags.writeable = False
        return view
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.replace(value, **{f.name: read_only(getattr(value, f.name))
                                             for f in dataclasses.fields(value)
                                             if isinstance(getattr(value, f.name), np.ndarray)})
    return value


def _shape(shape) -> str:
    return "[" + ", ".join(str(d) for d in shape) + "]"


def _kind(value) -> str:
    if value is None:
        return "None"
    if isinstance(value, np.ndarray):
        return f"an array of shape {_shape(value.shape)}"
    return f"a {type(value).__name__} ({value!r})"[:120] if np.isscalar(value) else f"a {type(value).__name__}"
