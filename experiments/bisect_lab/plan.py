"""The plan of a bisect: which implementation each part comes from (:class:`Source`), the checks to run
(:class:`Check`, :func:`plan_checks`) and what a check gave (:class:`CheckResult`)."""
from __future__ import annotations

import argparse
import dataclasses
from typing import NamedTuple, Sequence

from agents.reference.names import PART_NAMES


def part_assignment(text: str) -> tuple[str, str]:
    """``NAME=module:factory`` (``--part``, ``--exercise``) as (part name, spec) for argparse; the one parser of
    a part given on a command line, for the bisect and the doctor's probes."""
    name, sep, spec = text.partition("=")
    if not sep or ":" not in spec:
        raise argparse.ArgumentTypeError(f"expected NAME=module:factory such as collector=mypkg.parts:Collector, "
                                         f"got {text!r}")
    if name not in PART_NAMES:
        raise argparse.ArgumentTypeError(f"unknown part {name!r}; parts: {', '.join(PART_NAMES)}")
    return name, spec


class Source(NamedTuple):
    """Where the implementation of a part comes from; plain strings, so it travels to worker processes."""

    kind: str
    """``reference``, ``project``, ``user`` or ``bug``."""
    spec: str = ""
    """``module:factory`` for a user part, the bug's name for an injected one."""

    def label(self) -> str:
        return {"reference": "reference", "project": "project", "user": f"user {self.spec}",
                "bug": f"project with bug {self.spec}"}[self.kind]


@dataclasses.dataclass(frozen=True)
class Check:
    """One run of the criterion: which parts replace the reference's, over every seed."""

    label: str
    """What this check inserted, e.g. ``+ collector``."""
    inserted: tuple
    """Names of the parts inserted at this check (for the verdict)."""
    assignment: tuple
    """``(part, Source)`` pairs for the parts that are not the reference's."""


class NotRun(NamedTuple):
    """A seed of a check whose run was not waited for: the failure of another seed had decided the check."""

    seed: int
    passed: bool = False


@dataclasses.dataclass
class CheckResult:
    check: Check
    results: list
    """One ``agents.reference.Result`` per seed (or a dict with an ``error`` for a broken part, or
    :class:`NotRun`)."""
    seconds: float
    """Wall-clock from the end of the previous check (for check 0: from the start) to the end of this one:
    how long the bisect waited for it. Runs queued ahead overlap earlier checks, so this is not a run's
    duration, but the column adds up to the time of the whole bisect."""

    @property
    def passed(self) -> bool:
        return all(getattr(r, "passed", False) for r in self.results)


def plan_checks(order: Sequence[str], candidates: dict, one_at_a_time: bool) -> list[Check]:
    """Check 0 is the reference alone; then the parts of ``order``, cumulatively or each one alone."""
    checks = [Check("reference alone", (), ())]
    inserted: list = []
    for name in order:
        if one_at_a_time:
            checks.append(Check(f"{name} alone", (name,), ((name, candidates[name]),)))
        else:
            inserted.append((name, candidates[name]))
            checks.append(Check(f"+ {name}", (name,), tuple(inserted)))
    return checks


def candidate_sources(parts: dict[str, str], inject: str | None) -> dict[str, Source]:
    """Part -> the implementation under test: the project's, unless ``--part`` or ``--inject`` says otherwise."""
    candidates = {name: Source("project") for name in PART_NAMES}
    if inject is not None:
        from agents.reference.injected_bugs import BUGS
        candidates[BUGS[inject].part] = Source("bug", inject)
    for name, spec in parts.items():
        candidates[name] = Source("user", spec)
    return candidates
