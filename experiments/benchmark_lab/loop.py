"""The learner's loop in seconds: ``python -m experiments.benchmark_lab.loop [--before TREE] [--rounds N]``.

Times, in fresh processes and by the wall clock, the commands a learner waits for again and again: a right
exercise answer confirmed, a wrong one refused (by its contract, and by the learning check), the default
bisect, and a local sweep of 6 ``essay-cartpole`` runs on 2 workers (its efficiency as the sweep prints it).
With ``--before TREE`` (a checkout of other code, e.g. ``git worktree add /tmp/before HEAD``) every command
also runs from that tree, alternately with this one, round after round, on the same machine: the two columns
of docs/performance.md ("The learner's loop") come from one such run. Each cell is the fastest of the
rounds, as in the benchmark, with every round listed.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

COMMANDS = {
    "exercise, right answer": ["-m", "experiments.bisect", "--exercise", "returns=tests.exercise_solutions:returns"],
    "exercise, wrong (contract)": ["-m", "experiments.bisect", "--exercise",
                                   "returns=tests.exercise_solutions:returns_full"],
    "exercise, wrong (learning)": ["-m", "experiments.bisect", "--exercise",
                                   "policy=tests.exercise_solutions:policy_stale_sampler"],
    "default bisect": ["-m", "experiments.bisect"],
    "sweep, 6 runs, 2 workers": ["-m", "experiments.sweep", "--config", "essay-cartpole", "--seeds", "0-5",
                                 "--workers", "2", "--logdir", "{tmp}", "--name", "s"],
}
EXPECTED = {"exercise, right answer": 0, "exercise, wrong (contract)": 1, "exercise, wrong (learning)": 1,
            "default bisect": 0, "sweep, 6 runs, 2 workers": 0}
TARGETS = {"exercise, right answer": 15.0, "exercise, wrong (contract)": 8.0, "exercise, wrong (learning)": 8.0,
           "default bisect": 20.0}
"""Seconds of wall clock each command is meant to take at most (docs/learners-loop.md); the sweep's target is an
efficiency of 0.75."""


def timed(tree: str, words: list[str]) -> tuple[float, int, str]:
    """(wall seconds, exit code, stdout) of ``python WORDS`` run from ``tree``."""
    with tempfile.TemporaryDirectory() as tmp:
        command = [sys.executable] + [w.replace("{tmp}", tmp) for w in words]
        start = time.perf_counter()
        out = subprocess.run(command, cwd=tree, capture_output=True, text=True)
        return time.perf_counter() - start, out.returncode, out.stdout


def efficiency(stdout: str) -> float | None:
    found = re.search(r"\(efficiency ([0-9.]+)\)", stdout)
    return float(found.group(1)) if found else None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.benchmark_lab.loop", description=__doc__.split("\n")[0])
    p.add_argument("--before", metavar="TREE", help="also run every command from this checkout, alternately")
    p.add_argument("--rounds", type=int, default=2, help="rounds of every command (default 2; the fastest counts)")
    p.add_argument("--only", action="append", default=[], help="run only the commands whose name holds this")
    p.add_argument("--transcripts", metavar="DIR", help="write each command's last stdout to DIR/<tree>-<n>.txt")
    args = p.parse_args(argv)
    trees = {"after": HERE} if not args.before else {"before": os.path.abspath(args.before), "after": HERE}
    names = [n for n in COMMANDS if not args.only or any(o in n for o in args.only)]
    seconds: dict = {(n, t): [] for n in names for t in trees}
    effs: dict = {(n, t): [] for n in names for t in trees}
    for round_ in range(args.rounds):
        for name in names:
            for tree_name, tree in trees.items():
                wall, code, out = timed(tree, COMMANDS[name])
                if code != EXPECTED[name]:
                    print(f"{name} ({tree_name}): exit code {code}, expected {EXPECTED[name]}\n{out[-2000:]}",
                          file=sys.stderr)
                seconds[(name, tree_name)].append(wall)
                if args.transcripts:
                    os.makedirs(args.transcripts, exist_ok=True)
                    with open(os.path.join(args.transcripts, f"{tree_name}-{names.index(name)}.txt"), "w") as f:
                        f.write(out)
                if efficiency(out) is not None:
                    effs[(name, tree_name)].append(efficiency(out))
                print(f"round {round_ + 1}: {name:<28} {tree_name:<6} {wall:6.1f} s  exit {code}"
                      + (f"  efficiency {efficiency(out):.2f}" if efficiency(out) is not None else ""), flush=True)
    print(f"\n{'command':<28} " + "  ".join(f"{t:>24}" for t in trees) + "  target")
    for name in names:
        cells = []
        for t in trees:
            walls = seconds[(name, t)]
            cell = f"{min(walls):.1f} s ({', '.join(f'{w:.1f}' for w in walls)})"
            if effs[(name, t)]:
                cell = f"eff {max(effs[(name, t)]):.2f} ({', '.join(f'{e:.2f}' for e in effs[(name, t)])})"
            cells.append(f"{cell:>24}")
        target = f"<= {TARGETS[name]:g} s" if name in TARGETS else ">= 0.75 efficiency"
        print(f"{name:<28} " + "  ".join(cells) + f"  {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
