"""The doctor's verdicts: one per run (its findings, or the evidence that it looks healthy), a sweep's
summary, and the files it writes when asked (``--json``, ``--write``)."""
from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from agents.files import write_atomic
from experiments.doctor_lab.rules import SPIKE, WINDOW, Facts, Finding, _spike

REPORT_FILE = "doctor.md"
TEXT_TAG = "doctor/report"


@dataclasses.dataclass(frozen=True)
class Verdict:
    facts: Facts
    findings: list

    @property
    def records(self):
        return self.facts.records

    @property
    def top(self) -> Finding | None:
        return self.findings[0] if self.findings else None

    def healthy_evidence(self) -> str:
        f = self.facts
        target = f.records.target
        reached = ""
        if target is not None:
            hits = np.nonzero(f.average >= target.threshold)[0]
            reached = (f"; target {target.threshold:g} ({target.source}) reached at epoch {int(hits[0])}" if len(hits)
                       else f"; target {target.threshold:g} not reached yet")
        ratio, _ = _spike(f)
        return (f"{WINDOW}-epoch average return {f.best:.1f} at best (epoch {f.best_epoch}), {f.last:.1f} at the "
                f"last epoch, against {f.random.text()}{reached}; entropy {f.entropy[0]:.3f} -> {f.entropy[-1]:.3f}; "
                f"largest gradient-norm jump {ratio:.1f}x (a spike is {SPIKE:g}x)")

    def to_json(self) -> dict:
        r = self.records
        return {"run": r.shown, "status": r.status, "epochs": r.epochs, "env_id": r.config.env_id,
                "random_return": self.facts.random.mean,
                "findings": [finding.to_json() for finding in self.findings],
                "healthy_evidence": None if self.findings else self.healthy_evidence()}


def header(verdict: Verdict) -> str:
    r = verdict.records
    state = {"running": "still training: read as far as it goes", "stopped": "stopped", "failed": "failed",
             "finished": "finished"}.get(r.status, "no run.json")
    return f"{r.shown}: {r.config.env_id}, {r.epochs} of {r.config.epochs} epoch(s), {state}"


def lines(verdict: Verdict) -> list[str]:
    out = [header(verdict)]
    if not verdict.findings:
        out.append(f"  no finding: it looks healthy: {verdict.healthy_evidence()}")
        return out
    for number, finding in enumerate(verdict.findings, start=1):
        out.append(f"  {number}. [{finding.severity}] {finding.id}: {finding.sentence}")
        out.append(f"     evidence: {finding.evidence}")
        out.append(f"     do: {finding.suggestion}")
    return out


def one_line(verdict: Verdict) -> str:
    top = verdict.top
    if top is None:
        return "healthy"
    more = f" (+{len(verdict.findings) - 1} more)" if len(verdict.findings) > 1 else ""
    return f"{top.id}{more}"


def summary(names: list[str], verdicts: list[Verdict]) -> str:
    """``seed-3 and seed-7: collapse-after-learning; the others are healthy``."""
    groups: dict[str, list[str]] = {}
    for name, verdict in zip(names, verdicts):
        groups.setdefault(verdict.top.id if verdict.top else "healthy", []).append(name)
    healthy = groups.pop("healthy", [])
    parts = [f"{_joined(members)}: {cause}" for cause, members in groups.items()]
    if healthy:
        parts.append("the others are healthy" if parts else "every run looks healthy")
    return "; ".join(parts)


def _joined(names: list[str]) -> str:
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def markdown(verdict: Verdict) -> str:
    body = ["# Doctor's report", "", f"`{header(verdict)}`", ""]
    if not verdict.findings:
        body.append(f"No finding: it looks healthy: {verdict.healthy_evidence()}")
    for number, finding in enumerate(verdict.findings, start=1):
        body += [f"{number}. **{finding.id}** ({finding.severity}): {finding.sentence}", "",
                 f"   - evidence: {finding.evidence}", f"   - do: `{finding.suggestion}`", ""]
    return "\n".join(body).rstrip() + "\n"


def write_json(path: str, verdicts: list[Verdict], summary_text: str | None) -> None:
    write_atomic(path, json.dumps({"runs": [v.to_json() for v in verdicts], "summary": summary_text},
                                  indent=2) + "\n")


def write_into_run(verdict: Verdict) -> None:
    """``doctor.md`` in the run folder, and the same text as a TensorBoard text summary (Text dashboard) in an
    event file of its own, at the run's last epoch."""
    from blocs.tf1 import tf, tf1

    text = markdown(verdict)
    run_dir = verdict.records.run_dir
    write_atomic(os.path.join(run_dir, REPORT_FILE), text)
    graph = tf.Graph()
    with graph.as_default():
        summary_op = tf1.summary.text(TEXT_TAG, tf.constant(text))
        with tf1.Session(graph=graph) as session:
            serialized = session.run(summary_op)
        writer = tf1.summary.FileWriter(run_dir, filename_suffix=".doctor")  # graph mode: it refuses eager
        try:
            writer.add_summary(serialized, global_step=verdict.records.epochs - 1)
        finally:
            writer.close()
