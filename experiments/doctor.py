"""The doctor: ``python -m experiments.doctor RUN_DIR`` diagnoses a run that does not learn from what it left.

It reads the run's config.json, progress.csv and run.json (a finished run, a stopped one, or one still
training, as far as its rows go), measures the env's random policy in a few episodes, and prints a ranked
list of findings: what is wrong, the evidence, what to do. On a sweep folder it gives one verdict per run and
a summary. It writes nothing unless asked: ``--json OUT`` (the findings), ``--write`` (``doctor.md`` in the run
folder and a TensorBoard text summary). The rules are :mod:`experiments.doctor_lab.rules`; docs/doctor.md has
their thresholds and the runs that set them.
"""
from __future__ import annotations

import os
import sys

from blocs.errors import UsageError
from experiments.cli import stopping
from experiments.cli.arguments import ArgumentParser, display_path

PROG = "python -m experiments.doctor"
STOPPED = "stopped by {signal}; nothing was written"
FINDINGS_EXIT = 1
"""Exit code when at least one run has a finding (0: none)."""


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Diagnose a run (or every run of a sweep folder) from its records: "
                                              "a ranked list of findings, each with its evidence and what to do.")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run folder (tb_logs/<experiment>/<run>) or a sweep folder")
    p.add_argument("--json", metavar="OUT", help="also write the findings as JSON to OUT")
    p.add_argument("--write", action="store_true",
                   help="write the report into each run folder: doctor.md and a TensorBoard text summary")
    return p


def run_folders(folder: str) -> tuple[list[str], list[str], bool]:
    """(names, run folders, is a sweep) of ``folder``: the run itself, or every run of a sweep folder."""
    from experiments.doctor_lab.records import is_run, read_records
    from experiments.sweep_lab.state import SWEEP_FILE, read_sweep, run_folders as sweep_runs

    if is_run(folder) or not os.path.isfile(os.path.join(folder, SWEEP_FILE)):
        read_records(folder)  # a folder that is not a run: one line, before anything else
        return [os.path.basename(os.path.normpath(folder))], [folder], False
    read_sweep(folder)  # a sweep.json mid-write or damaged: one line
    names = sweep_runs(folder)
    if not names:
        raise UsageError(f"sweep folder {display_path(folder)!r} has no run folder yet; nothing to diagnose")
    return names, [os.path.join(folder, name) for name in names], True


def diagnose_folder(run_dir: str, randoms: dict):
    from experiments.doctor_lab import random_policy
    from experiments.doctor_lab.records import read_records
    from experiments.doctor_lab.report import Verdict
    from experiments.doctor_lab.rules import Facts, diagnose

    records = read_records(run_dir)
    env_id = records.config.env_id
    if env_id not in randoms:
        randoms[env_id] = random_policy.measure(env_id, records.config.seed)
    facts = Facts.of(records, randoms[env_id])
    return Verdict(facts, diagnose(facts))


def check_json_out(path: str) -> None:
    parent = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path) or not os.path.isdir(parent) or not os.access(parent, os.W_OK):
        raise UsageError(f"cannot write --json {path!r}: pass a file in an existing, writable folder")


def main(argv: list[str] | None = None) -> int:
    from experiments.doctor_lab import report

    args = build_parser().parse_args(argv)
    if args.json:
        check_json_out(args.json)
    names, folders, is_sweep = run_folders(args.run_dir)
    randoms: dict = {}
    verdicts, diagnosed = [], []
    for name, folder in zip(names, folders):
        try:
            verdict = diagnose_folder(folder, randoms)
        except UsageError as exc:
            if not is_sweep:
                raise
            print(f"{name}: not diagnosed: {exc}")
            continue
        verdicts.append(verdict)
        diagnosed.append(name)
        print("\n".join(report.lines(verdict)) if not is_sweep else f"{name}: {report.one_line(verdict)}")
    if is_sweep and not verdicts:
        raise UsageError(f"no run of the sweep folder {display_path(args.run_dir)!r} can be diagnosed yet")
    summary = report.summary(diagnosed, verdicts) if is_sweep else None
    if is_sweep:
        print(f"summary: {summary}")
        for verdict in verdicts:
            if verdict.findings:
                print("\n" + "\n".join(report.lines(verdict)))
    if args.json:
        report.write_json(args.json, verdicts, summary)
        print(f"wrote {display_path(args.json)}")
    if args.write:
        for verdict in verdicts:
            report.write_into_run(verdict)
        print(f"wrote {report.REPORT_FILE} and a TensorBoard text summary into {len(verdicts)} run folder(s)")
    return FINDINGS_EXIT if any(v.findings for v in verdicts) else 0


def entry(argv: list[str] | None = None) -> int:
    return stopping.entry(main, argv, PROG, STOPPED)


if __name__ == "__main__":
    sys.exit(entry())
