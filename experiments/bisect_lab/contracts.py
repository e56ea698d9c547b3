"""The exercises' contract checks: each part's signature and what it must compute, on small hand-made inputs
whose answers are known (:func:`check_contract`). The first failed check raises :class:`ContractFailure`; its
message shows the input that failed (the row of a batch, with its rewards and mask), what was expected and
what came, which always differ, and names the mistake where the answer shows which one it is.

A part's checks are a probe, run where the part is imported, and a judge, run in the command's process
(:mod:`experiments.bisect_lab.contract_base`), each in the module that :data:`PROBE_MODULES` and
:data:`JUDGE_MODULES` name, imported only when that part is checked. No judge imports TensorFlow, and neither
do the probes of the numpy parts (returns, batching, collector): an exercise of one of those runs without it.
The graph parts' probes (:mod:`experiments.bisect_lab.graph_probes`) build the part into a graph."""
from __future__ import annotations

import importlib
from typing import Callable

from experiments.bisect_lab.contract_base import ContractFailure, Probe, Report, Seen

_NUMPY, _COLLECTOR = "experiments.bisect_lab.numpy_contracts", "experiments.bisect_lab.collector_contract"
_GRAPH_PROBES, _GRAPH_JUDGES = "experiments.bisect_lab.graph_probes", "experiments.bisect_lab.graph_judges"

PROBE_MODULES = {"returns": _NUMPY, "batching": _NUMPY, "collector": _COLLECTOR, "loss": _GRAPH_PROBES,
                 "placeholders": _GRAPH_PROBES, "optimizer": _GRAPH_PROBES, "policy": _GRAPH_PROBES}
"""Part -> the module of its probe (in its ``PROBES``): what the contract stage's worker imports before the
learner's module (:func:`experiments.bisect_lab.contract_stage.stage_modules`)."""
JUDGE_MODULES = {"returns": _NUMPY, "batching": _NUMPY, "collector": _COLLECTOR, "loss": _GRAPH_JUDGES,
                 "placeholders": _GRAPH_JUDGES, "optimizer": _GRAPH_JUDGES, "policy": _GRAPH_JUDGES}
"""Part -> the module of its judge (in its ``JUDGES``), which imports no TensorFlow."""


def probe(part: str, fn: Callable, record: Probe | None = None) -> Probe:
    """Run the probe of ``part`` on ``fn`` into ``record`` (a new one if None): the record, ending at the first
    failure."""
    record = Probe() if record is None else record
    run = importlib.import_module(PROBE_MODULES[part]).PROBES[part]
    try:
        run(fn, record)
    except ContractFailure as exc:
        record.failed(exc)
    return record


def judge(part: str, entries: list, error: ContractFailure | None = None) -> Report:
    """The judge of ``part`` on a probe's record; ContractFailure at the first check that fails."""
    report = Report(part)
    seen = Seen(entries, report, error)
    run = importlib.import_module(JUDGE_MODULES[part]).JUDGES[part]
    try:
        run(seen, report)
        seen.finish()  # what the probe recorded after the last value the judge read (a thread's failure)
    except ContractFailure as exc:
        exc.passed = list(report.passed)
        raise
    return report


def check_contract(part: str, fn: Callable) -> Report:
    """Every contract check of ``part`` on ``fn`` in this process (the probe, then the judge on its record);
    ContractFailure at the first that fails."""
    record = probe(part, fn)
    return judge(part, record.entries, record.error)
