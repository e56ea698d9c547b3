"""The measurements behind the probe ladder's goals and budgets (docs/doctor.md, "The probe ladder").

``python -m tests.doctor_probes GROUP [SEEDS [LABELS [RUNGS]]]`` trains every rung of the ladder (or the RUNGS
named), without stopping at a failure, for one group of set-ups (those whose label holds one of the words of
LABELS, or all), and prints one line per set-up, rung and seed: passed or not, the epoch it passed
at, the best moving average and the seconds. Groups:

- ``healthy``: the project's own configuration (the essay-cartpole preset's hyperparameters) in the Trainer,
  the project's parts and the reference's own in the bisect's loop;
- ``bugs``: each of ``agents.reference.injected_bugs.BUGS`` in the project's parts, and wrong parts a user might write
  (``tests/exercise_solutions.py``);
- ``benchmark [TIMES [FLAGS...]]``: the whole ladder as a user runs it, timed in fresh processes;
- ``corpus``: the corpus's broken set-ups (``tests/doctor_corpus.py``) whose fault a probe can hold: the
  project's Trainer with the fault patched in.
"""
from __future__ import annotations

import contextlib
import sys

from tests import doctor_corpus

CORPUS_CASES = ("loss-sign", "next-obs", "own-reward", "batch-averaged", "broadcast", "shuffled", "front-padded",
                "mask-ignored", "no-epsilon", "exp-weights", "rewards-shifted", "normaliser-padding")
"""Corpus set-ups that are a part's fault (the others change the learning rate, the env or a baseline's)."""
USER_PARTS = {"loss=tests.exercise_solutions:loss_ascending": "loss",
              "returns=tests.exercise_solutions:returns_full": "returns",
              "returns=tests.exercise_solutions:returns_forward": "returns",
              "batching=tests.exercise_solutions:batching_front_padded": "batching",
              "policy=tests.exercise_solutions:policy_stale_sampler": "policy",
              "optimizer=tests.exercise_solutions:optimizer_ascending": "optimizer"}


def project_config():
    from experiments.presets import get_preset

    return get_preset("essay-cartpole")


def project_parts(**replaced):
    from agents.reference import project_parts as own
    from agents.reference import harness

    return harness.Parts(**{**own.parts(True), **replaced})


def bug_parts(name: str):
    from agents.reference.injected_bugs import BUGS

    bug = BUGS[name]
    return project_parts(**{bug.part: bug.make(True)})


def user_parts(assignment: str):
    from experiments.bisect_lab.engine import load_factory

    part, spec = assignment.split("=", 1)
    return project_parts(**{part: load_factory(spec)})


def setups(group: str):
    """(label, parts or None, a context manager factory or None) for ``group``."""
    from agents.reference import harness
    from agents.reference.injected_bugs import BUGS

    if group == "healthy":
        return [("config essay-cartpole", None, None), ("project parts", project_parts(), None),
                ("reference parts", harness.Parts(), None)]
    if group == "bugs":
        return [(f"inject {name}", bug_parts(name), None) for name in BUGS] + \
               [(f"part {spec}", user_parts(spec), None) for spec in USER_PARTS]
    if group == "corpus":
        return [(f"corpus {name}", None, doctor_corpus.BY_NAME[name].patch) for name in CORPUS_CASES]
    raise SystemExit(f"unknown group {group!r}: healthy, bugs or corpus")


def measure(label: str, parts, patch, seeds, probe_names=None) -> list:
    from experiments.doctor_lab import probes

    config = project_config()
    rows = []
    for probe in probes.LADDER:
        if (probe_names and probe.name not in probe_names) or (parts is not None and not probe.discrete):
            continue
        for seed in seeds:
            with patch() if patch else contextlib.nullcontext():
                outcome = probes.train_config(probe, config, seed) if parts is None \
                    else probes.train_parts(probe, parts, config, seed)
            rows.append((label, probe.name, seed, outcome))
            print(f"{label:<60} {probe.name:<16} seed {seed}: {'pass' if outcome.passed else 'FAIL'} "
                  f"epoch {outcome.epoch} best {outcome.best:.3g} {outcome.seconds:.1f}s {outcome.error[:80]}",
                  flush=True)
    return rows


def benchmark(times: int, more: list[str]) -> int:
    """The whole ladder as a user runs it, ``python -m experiments.doctor --probe`` in a fresh process (importing
    TensorFlow included), ``times`` times: each wall time, then the median."""
    import statistics
    import subprocess
    import time

    walls = []
    for _ in range(times):
        start = time.perf_counter()
        result = subprocess.run([sys.executable, "-m", "experiments.doctor", "--probe", *more], capture_output=True,
                                text=True)
        walls.append(time.perf_counter() - start)
        rungs = [line for line in result.stdout.splitlines() if line.startswith("[")]
        said = "" if rungs else f" ({(result.stderr.strip().splitlines() or [''])[-1]})"
        print(f"exit {result.returncode}, {len(rungs)} rung(s), {walls[-1]:.1f} s wall{said}", flush=True)
    print(f"median {statistics.median(walls):.1f} s, min {min(walls):.1f} s, max {max(walls):.1f} s over {times} runs")
    return 0


def main(argv: list[str]) -> int:
    group = argv[0]
    if group == "benchmark":
        return benchmark(int(argv[1]) if len(argv) > 1 else 3, argv[2:])
    seeds = [int(s) for s in argv[1].split(",")] if len(argv) > 1 else [0, 1, 2]
    only = argv[2].split(",") if len(argv) > 2 and argv[2] != "all" else None
    rungs = argv[3].split(",") if len(argv) > 3 else None
    for label, parts, patch in setups(group):
        if only and not any(word in label for word in only):
            continue
        measure(label, parts, patch, seeds, rungs)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
