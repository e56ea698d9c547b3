"""The doctor's verdict on each finished run of a sweep, for the sweep's final table: the top finding's id, or
None for a run that looks healthy or cannot be diagnosed (fewer than two epochs, no progress.csv)."""
from __future__ import annotations

from blocs.errors import UsageError


def top_findings(run_dirs: dict) -> dict:
    """key -> the top finding's id (or None) of each run folder of ``run_dirs`` (key -> folder)."""
    from experiments.doctor_lab import random_policy
    from experiments.doctor_lab.records import read_records
    from experiments.doctor_lab.rules import Facts, diagnose

    randoms: dict = {}
    marks = {}
    for key, run_dir in run_dirs.items():
        try:
            records = read_records(run_dir)
            env_id = records.config.env_id
            if env_id not in randoms:
                randoms[env_id] = random_policy.measure(env_id, records.config.seed)
            findings = diagnose(Facts.of(records, randoms[env_id]))
        except (UsageError, OSError, ValueError):  # too short to tell, or a folder the run never wrote
            marks[key] = None
            continue
        marks[key] = findings[0].id if findings else None
    return marks
