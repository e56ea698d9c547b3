"""The doctor: ``python -m experiments.doctor RUN_DIR`` diagnoses a run that does not learn from what it left.

It reads the run's config.json, progress.csv and run.json (a finished run, a stopped one, or one still
training, as far as its rows go), measures the env's random policy in a few episodes, and prints a ranked
list of findings: what is wrong, the evidence, what to do. On a sweep folder it gives one verdict per run and
a summary. It writes nothing unless asked: ``--json OUT`` (the findings), ``--write`` (``doctor.md`` in the run
folder and a TensorBoard text summary). A run its records leave stalled below its target with no other cause
gets its gradient's signal-to-noise measured from its last checkpoint (TensorFlow and a few batches). The
rules are :mod:`experiments.doctor_lab.rules`; docs/doctor.md has
their thresholds and the runs that set them.
"""
from __future__ import annotations

import os
import sys

from blocs.config import SEED_LIMIT
from blocs.errors import UsageError
from experiments.bisect_lab.plan import part_assignment
from experiments.cli import stopping
from experiments.cli.arguments import (ArgumentParser, add_config_arguments, config_from_args, config_from_run,
                                       config_overrides, display_path, int_list)
from experiments.doctor_lab import gradient_noise, probe_command, random_policy, report
from experiments.doctor_lab.probe_command import PROBE_FIELDS
from experiments.doctor_lab.records import is_run, read_records
from experiments.doctor_lab.report import Verdict
from experiments.doctor_lab.rules import Facts, diagnose
from experiments.sweep_lab.state import SWEEP_FILE, read_sweep
from experiments.sweep_lab.state import run_folders as sweep_runs

PROG = "python -m experiments.doctor"
STOPPED = "stopped by {signal}; nothing was written"
FINDINGS_EXIT = 1
"""Exit code when at least one run has a finding (0: none)."""


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Diagnose a run (or every run of a sweep folder) from its records: "
                                              "a ranked list of findings, each with its evidence and what to do.")
    p.add_argument("run_dir", metavar="RUN_DIR", nargs="?",
                   help="a run folder (tb_logs/<experiment>/<run>) or a sweep folder; with --probe, the run whose "
                        "configuration is probed (optional)")
    p.add_argument("--json", metavar="OUT", help="also write the findings as JSON to OUT")
    p.add_argument("--write", action="store_true",
                   help="write the report into each run folder: doctor.md and a TensorBoard text summary")
    probe = p.add_argument_group("the probe ladder", "--probe trains a configuration (the --config preset, or "
                                 "RUN_DIR's, with the flags below) or parts for a few seconds on each of a ladder "
                                 "of tiny envs, and names the first capability that fails")
    probe.add_argument("--probe", action="store_true", help="run the probe ladder instead of reading a run's records")
    probe.add_argument("--seeds", type=int_list, default=(0, 1, 2), metavar="0,1,2",
                       help="seeds of every rung; each must pass (default: 0,1,2)")
    probe.add_argument("--part", type=part_assignment, action="append", default=[], metavar="NAME=module:factory",
                       help="probe your own part in the bisect's reference loop (repeatable), as bisect takes it")
    probe.add_argument("--inject", metavar="BUG", help="probe a known-broken project part (bisect --inject list)")
    add_config_arguments(probe, only=PROBE_FIELDS)
    return p


def probe(args) -> int:
    """``--probe``: the ladder on the configuration of the flags (on RUN_DIR's config when one is given)."""
    seeds = tuple(args.seeds)
    if not seeds or min(seeds) < 0 or max(seeds) >= SEED_LIMIT or len(set(seeds)) != len(seeds):
        shown = ",".join(map(str, seeds)) or "none"
        raise UsageError(f"--seeds: expected distinct seeds >= 0 and < 2**63, got {shown}")
    if args.write:
        raise UsageError("--write writes a run's report; the probe ladder writes only --json")
    if args.run_dir is not None:
        from experiments.doctor_lab.records import is_run
        from experiments.runs.layout import read_config

        if not is_run(args.run_dir):
            raise UsageError(f"{display_path(args.run_dir)!r} is not a run folder (it has no config.json); --probe "
                             f"takes a run folder, or no folder and the train flags")
        config = config_from_run(read_config(args.run_dir), args)
    else:
        config = config_from_args(args)
    return probe_command.run(args, config, seeds, sys.stdout)


def run_folders(folder: str) -> tuple[list[str], list[str], bool]:
    """(names, run folders, is a sweep) of ``folder``: the run itself, or every run of a sweep folder."""
    if is_run(folder) or not os.path.isfile(os.path.join(folder, SWEEP_FILE)):
        read_records(folder)  # a folder that is not a run: one line, before anything else
        return [os.path.basename(os.path.normpath(folder))], [folder], False
    read_sweep(folder)  # a sweep.json mid-write or damaged: one line
    names = sweep_runs(folder)
    if not names:
        raise UsageError(f"sweep folder {display_path(folder)!r} has no run folder yet; nothing to diagnose")
    return names, [os.path.join(folder, name) for name in names], True


def diagnose_folder(run_dir: str, randoms: dict):
    records = read_records(run_dir)
    env_id = records.config.env_id
    if env_id not in randoms:
        randoms[env_id] = random_policy.measure(env_id, records.config.seed)
    facts = Facts.of(records, randoms[env_id])
    return Verdict(facts, diagnose(facts, gradient_noise.of_records))


def check_json_out(path: str) -> None:
    parent = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path) or not os.path.isdir(parent) or not os.access(parent, os.W_OK):
        raise UsageError(f"cannot write --json {path!r}: pass a file in an existing, writable folder")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.json:
        check_json_out(args.json)
    if args.probe:
        return probe(args)
    given = [flag for flag, value in (("--part", args.part), ("--inject", args.inject)) if value] + \
        [f"--{name.replace('_', '-')}" for name in config_overrides(args)]
    if given or args.seeds != (0, 1, 2) or args.config != "essay-cartpole":
        raise UsageError(f"{', '.join(given) or '--seeds/--config'} only with --probe: a run is diagnosed from its "
                         f"records as it ran")
    if args.run_dir is None:
        raise UsageError("pass RUN_DIR (a run folder or a sweep folder), or --probe to run the probe ladder")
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
