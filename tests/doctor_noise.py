"""How the thresholds of the doctor's ``high-variance-gradient`` rule were measured (docs/doctor.md).

``python -m tests.doctor_noise OUT NAME[,NAME...] SEEDS`` trains each set-up of :data:`SETUPS` on each seed
(comma-separated; a corpus set-up of tests/doctor_corpus.py by its name, with its fault) into ``OUT``, one at
a time, then prints what the records rules find and the gradient's
signal-to-noise ratio at the run's last checkpoint (:mod:`experiments.doctor_lab.gradient_noise`), with the
time the measurement took in this process (TensorFlow already imported).
"""
from __future__ import annotations

import sys

from tests.doctor_corpus import BASE, Case

SETUPS = {
    "healthy": {},
    "healthy-10": {"epochs": 10},
    "healthy-5": {"epochs": 5},
    "full-1000": {"reward_to_go": False},
    "full-500": {"reward_to_go": False, "batch_size": 500},
    "full-200": {"reward_to_go": False, "batch_size": 200, "num_envs": 1, "epochs": 150},
    "full-100": {"reward_to_go": False, "batch_size": 100, "num_envs": 1, "epochs": 150},
    "full-50": {"reward_to_go": False, "batch_size": 50, "num_envs": 1, "epochs": 150},
    "rtg-100": {"batch_size": 100, "num_envs": 1, "epochs": 150},
    "rtg-200": {"batch_size": 200, "num_envs": 1, "epochs": 150},
    "full-mean-100": {"reward_to_go": False, "batch_size": 100, "num_envs": 1, "epochs": 150, "baseline": "mean"},
    "essay-10": {"batch_size": 5000, "num_envs": 25, "lr": 1e-2, "hidden_sizes": (64,), "activation": "tanh",
                 "epochs": 10},
}


def main(argv: list[str]) -> int:
    from experiments.doctor_lab import gradient_noise, random_policy, rules
    from experiments.doctor_lab.records import read_records
    from tests import doctor_corpus

    out, names, seeds = argv[0], argv[1].split(","), [int(s) for s in argv[2].split(",")]
    random = random_policy.measure(BASE.env_id)
    for name in names:
        for seed in seeds:
            case = doctor_corpus.BY_NAME[name] if name in doctor_corpus.BY_NAME else Case(name, None, name,
                                                                                          SETUPS[name])
            run_dir = doctor_corpus.train(case, out, seed)
            records = read_records(run_dir)
            facts = rules.Facts.of(records, random)
            found = [f.id for f in rules.diagnose(facts)]
            m = gradient_noise.measure(run_dir, records.config)
            print(f"{name} seed {seed}: best {facts.best:.0f} last {facts.last:.0f} found {found or '-'}; "
                  f"{m.estimator} ratio {m.ratio.ratio:.3f} (signal {m.ratio.signal:.3g}, noise {m.ratio.noise:.3g}, "
                  f"{m.reference.ratio:.3f} for rtg+mean, {m.trajectories_per_batch:.1f} trajectories, "
                  f"return {m.return_mean:.0f}) {m.seconds:.1f} s",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
