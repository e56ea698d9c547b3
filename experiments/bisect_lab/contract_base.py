"""What every contract check of the exercises shares: the failure it raises (:class:`ContractFailure`, with the
two texts it sets side by side), the report of the checks passed, the call of the learner's code, and numbers
written as a reader writes them, with as many digits as it takes for expected and got to differ."""
from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from agents.reference import parts as reference
from blocs.errors import message_line, stopped_by_signal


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


def call_part(report: Report, what: str, fn: Callable, *args):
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
    except (Exception, KeyboardInterrupt) as exc:
        if stopped_by_signal(exc):  # a KeyboardInterrupt the solution did not raise itself: a stop
            raise
        text = message_line(exc, empty="")
        raise ContractFailure(f"{what} raised {type(exc).__name__}: {text}") from None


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
