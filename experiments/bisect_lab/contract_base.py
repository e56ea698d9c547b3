"""What every contract check of the exercises shares: the failure it raises (:class:`ContractFailure`, with the
two texts it sets side by side), the report of the checks passed, the call of the learner's code, and numbers
written as a reader writes them, with as many digits as it takes for expected and got to differ.

A contract check is two halves. Its probe calls the learner's code (in a worker process of its own, where that
code is imported) and records, in order, what came back as plain data (:class:`Probe`, :func:`plain`): numbers
and arrays, the checks passed on graph objects, or the failure that ended it. Its judge compares that record
with the right answers, computed from the check's own inputs in the command's process, where the learner's
code never ran (:class:`Seen`): a solution that changes numpy or the checks cannot change their verdict."""
from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from agents.reference import numpy_parts as reference
from blocs.errors import exception_line, stopped_by_signal


class ContractFailure(Exception):
    """A solution does not do what its exercise asks. ``expected`` and ``got`` are the two texts the message
    sets side by side (None for a failure that is not a comparison: the part raised, or is still a stub)."""

    def __init__(self, message: str, expected: str | None = None, got: str | None = None):
        super().__init__(message)
        self.expected, self.got = expected, got
        self.passed: list = []
        """The checks passed before this one failed (set by ``check_contract``)."""


@dataclasses.dataclass
class Report:
    part: str
    passed: list = dataclasses.field(default_factory=list)
    """Names of the contract checks passed, in order."""


def expect(ok: bool, message: str, expected: str, got: str) -> None:
    """Fail the contract with ``message`` unless ``ok``."""
    if not ok:
        raise ContractFailure(message, expected, got)


def from_part_error(exc: reference.PartError, prefix: str, replacement: str) -> ContractFailure:
    return ContractFailure(str(exc).replace(prefix, replacement), exc.expected, exc.got)


class Opaque:
    """What stands for a value that is not plain data (an object of the learner's classes, a tensor) in a
    probe's record: its type's name only, so that reading the record imports none of the learner's code."""

    def __init__(self, type_name: str):
        self.type_name = type_name

    def __repr__(self) -> str:
        return f"<{self.type_name}>"


_ARRAY, _EMPTY, _NDARRAY, _GENERIC, _ENUMERATE = np.array, np.empty, np.ndarray, np.generic, np.ndenumerate
"""Taken when this module is imported, before the learner's code is: what :func:`plain` uses, whatever that
code later does to numpy."""
_SCALARS = (bool, int, float, complex, str, bytes, type(None))


def plain(value):
    """``value`` as plain data to send from the probe's process: builtin scalars, lists and tuples (a named
    tuple as a tuple), numpy arrays and scalars of numpy's own classes; anything else as :class:`Opaque`."""
    if type(value) in _SCALARS:
        return value
    if isinstance(value, _GENERIC):
        return _ARRAY(value)[()]
    if isinstance(value, _NDARRAY):
        if value.dtype.kind in "biufcUSmM":
            return _ARRAY(value)
        out = _EMPTY(value.shape, dtype=object)
        for index, item in _ENUMERATE(value):
            out[index] = plain(item)
        return out
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value] if isinstance(value, list) else tuple(plain(v) for v in value)
    if isinstance(value, dict) and all(type(k) is str for k in value):
        return {k: plain(v) for k, v in value.items()}
    return Opaque(type(value).__name__)


class Probe:
    """The record of a probe, in order: ``("value", data)``, ``("passed", name)`` and at most one
    ``("failed", message, expected, got)``, its last entry; ``error`` is that failure itself (in this process)."""

    def __init__(self):
        self.entries: list = []
        self.error: ContractFailure | None = None

    def value(self, data) -> None:
        self.entries.append(("value", plain(data)))

    def passed(self, name: str) -> None:
        self.entries.append(("passed", name))

    def failed(self, exc: ContractFailure) -> None:
        self.entries.append(("failed", str(exc), exc.expected, exc.got))
        self.error = exc


class Seen:
    """A probe's record as its judge reads it: :meth:`next` gives the next value, after adding the checks
    passed before it to ``report``, and raises the failure recorded there when it comes to it."""

    def __init__(self, entries: list, report: Report, error: ContractFailure | None = None):
        self.entries, self.report, self.error = list(entries), report, error

    def next(self):
        while self.entries:
            kind, *rest = self.entries.pop(0)
            if kind == "passed":
                self.report.passed.append(rest[0])
            elif kind == "failed":
                raise self.error if self.error is not None else ContractFailure(*rest)
            else:
                return rest[0]
        raise ContractFailure("the contract checks' record ended early: the part's process sent less than "
                              "the checks asked for")

    def finish(self) -> None:
        """The checks passed (or the failure) recorded after the last value."""
        self.entries.append(("value", None))
        self.next()
        if self.entries:
            raise ContractFailure("the contract checks' record has more than the checks asked for")


def call_part(what: str, fn: Callable, *args):
    """Call the learner's code; its exceptions become a failure in the exercise's words."""
    try:
        return fn(*args)
    except ContractFailure:
        raise
    except NotImplementedError as exc:
        text = f" ({exc})" if str(exc) else ""
        raise ContractFailure(f"{what} raised NotImplementedError{text}: fill in the stub first (its docstring "
                              f"says what it must do)") from None
    except SystemExit as exc:
        raise ContractFailure(f"{what} called sys.exit({exc.code!r}); a solution must raise or return, not exit "
                              f"the process") from None
    except BaseException as exc:  # noqa: B902 - GeneratorExit and a solution's own BaseException subclasses too
        if stopped_by_signal(exc):  # a KeyboardInterrupt the solution did not raise itself: a stop
            raise
        raise ContractFailure(f"{what} raised {exception_line(exc)}") from None


def close(got, want, atol=1e-5) -> bool:
    got = np.asarray(got, dtype=np.float64)
    return got.shape == np.shape(want) and bool(np.allclose(got, want, atol=atol, rtol=1e-5))


def fmt(values, digits: int = 4) -> str:
    """Numbers as a reader writes them: [1.5, 1, 2], not [1.5, 1.0, 2.0]; nested lists kept."""
    values = np.asarray(values)
    if values.ndim == 0:
        value = values.item()
        return f"{value + 0.0:.{digits}g}" if isinstance(value, float) else str(value)  # + 0.0: no -0
    return "[" + ", ".join(fmt(v, digits) for v in values) + "]"


def pair(want, got) -> tuple[str, str]:
    """``want`` and ``got`` written with as many digits as it takes for the two texts to differ."""
    for digits in (4, 6, 9, 17):
        a, b = fmt(want, digits), fmt(got, digits)
        if a != b:
            break
    return a, b
