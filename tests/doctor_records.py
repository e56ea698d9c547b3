"""Run folders written by hand (config.json, progress.csv, run.json) with the curves a rule of the doctor
looks at, for the doctor's and the sweep's tests."""
import json
import os

import numpy as np

from blocs.config import Config


COLUMNS = ["epoch", "env_steps", "trajectories", "return_mean", "return_std", "return_min", "return_max",
           "length_mean", "loss", "entropy", "seconds", "grad_norm"]


def healthy_curve(epochs=30):
    returns = np.minimum(22 + 8 * np.arange(epochs), 200.0)
    entropy = 0.693 - 0.004 * np.arange(epochs)
    return returns, entropy, np.full(epochs, 1.5)


def write_run(folder, returns, entropy, grad_norm, extra=None, status="finished", reason=None, **changes):
    os.makedirs(folder, exist_ok=True)
    config = Config(name="doctor-test", env_id="CartPole-v0", epochs=changes.pop("epochs", len(returns)),
                    batch_size=1000, **changes)
    with open(os.path.join(folder, "config.json"), "w") as f:
        f.write(config.to_json())
    extra = extra or {}  # a column of COLUMNS given here replaces the written one
    header = COLUMNS + [k for k in extra if k not in COLUMNS]
    lines = [",".join(header)]
    for t, (r, h, g) in enumerate(zip(returns, entropy, grad_norm)):
        row = dict(zip(COLUMNS, [t, 1000 * (t + 1), 10, r, 1, r, r, r, 1.0, h, t, g]))
        row.update({k: extra[k][t] for k in extra})
        lines.append(",".join(str(row[k]) for k in header))
    with open(os.path.join(folder, "progress.csv"), "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(os.path.join(folder, "run.json"), "w") as f:
        json.dump({"sessions": [{"status": status, "reason": reason}]}, f)
    return folder
