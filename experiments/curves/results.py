"""The presets' results over seeds, as ``reproduce`` writes them: a summary per preset, the results page
and each preset's learning curves."""
from __future__ import annotations

import datetime
import os
import platform

import numpy as np

from blocs.criterion import SOLVED_EPISODES, WINDOW
from experiments.curves.statistics import solve_statistics, solved_env_steps
from experiments.presets import PRESETS, TARGETS, epoch_reaching


def summarize(preset: str, runs: list[dict]) -> dict:
    target = TARGETS[preset]
    finals = [target.criterion.moving_average([r["return_mean"] for r in run["rows"]])[-1] for run in runs]
    reached = [epoch_reaching(run["rows"], target) for run in runs]
    solved = [solved_env_steps({key: [row[key] for row in run["rows"]] for key in ("solved_env_steps",)
                                if run["rows"] and key in run["rows"][0]}) for run in runs]
    return {
        "preset": preset, "env_id": PRESETS[preset].env_id, "target": target,
        "seeds": [run["seed"] for run in runs],
        "env_steps": float(np.mean([run["rows"][-1]["env_steps"] for run in runs])),
        "final_mean": float(np.mean(finals)), "final_std": float(np.std(finals)),
        "reached": reached, "solved": solved,
        "train_seconds": float(np.mean([run["rows"][-1]["seconds"] for run in runs])),
        "wall": float(np.mean(walls)) if (walls := [run["wall"] for run in runs if run["wall"] is not None]) else None,
    }


def machine_description() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        if names:
            cpu = names[0]
    except OSError:
        pass
    import gymnasium

    from blocs.tf1 import tf
    return (f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}; Python "
            f"{platform.python_version()}, TensorFlow {tf.__version__}, gymnasium {gymnasium.__version__}")


def results_markdown(summaries: list[dict], machine: str, command: str, jobs: int) -> str:
    lines = [
        "# Reproduction results", "",
        f"Written by `{command}` on {datetime.date.today().isoformat()}.", "",
        f"Machine: {machine}. Runs at a time: {jobs}.", "",
        f"Final MA is the moving average of the batch mean return over the last {WINDOW} epochs, as mean ± std "
        f"over the seeds. Reached lists, per seed, the first epoch whose {WINDOW}-epoch moving average meets the "
        "target "
        "(– if never). Train s is the training wall-clock of one run (sampling, update, logging); wall s adds "
        "building the run's env and graph in a worker that has imported TensorFlow already (– for runs trained by "
        "an earlier invocation). Both are means over the seeds. Solved is Gym's criterion: the env steps at which "
        f"the mean return of the last {SOLVED_EPISODES} completed episodes first reached the env's reward "
        "threshold, per seed, then the median and the largest over the seeds (– for a seed that never solved, "
        "which counts as later than any that did).", "",
        "| preset | env | target | seeds | env steps | final MA (mean ± std) | reached (epoch per seed) "
        "| solved (env steps per seed; median / max) | train s | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        target = s["target"]
        within = f" within {target.max_env_steps / 1e6:g}M steps" if target.max_env_steps else ""
        reached = ", ".join("–" if epoch is None else str(epoch) for epoch in s["reached"])
        hits = sum(epoch is not None for epoch in s["reached"])
        lines.append(
            f"| `{s['preset']}` | {s['env_id']} | ≥ {target.threshold:g}{within} | "
            f"{','.join(map(str, s['seeds']))} | {s['env_steps']:,.0f} | {s['final_mean']:.1f} ± {s['final_std']:.1f} "
            f"| {hits}/{len(s['reached'])}: {reached} | {solved_cell(s['solved'])} | {s['train_seconds']:.0f} | "
            f"{'–' if s['wall'] is None else format(s['wall'], '.0f')} |")
    lines += ["", "Learning curves (batch mean return per epoch, one line per seed; the dashed line is the "
              "target):", ""]
    lines += [f"![{s['preset']}](curves/{s['preset']}.png)" for s in summaries]
    return "\n".join(lines) + "\n"


def solved_cell(solved: list) -> str:
    """``21,290, 19,850, – (median 21,290 / max –)``; ``–`` alone when the runs predate the column."""
    if any(s is ... for s in solved):
        return "–"
    stats = solve_statistics(solved)

    def steps(value):
        return "–" if value is None or value == float("inf") else f"{value:,.0f}"

    per_seed = ", ".join(steps(s) for s in solved)
    return f"{per_seed} (median {steps(stats['solved_median'])} / max {steps(stats['solved_max'])})"


def plot_curves(preset: str, runs: list[dict], path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    target = TARGETS[preset]
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    for run in runs:
        steps = np.array([r["env_steps"] for r in run["rows"]])
        returns = np.array([r["return_mean"] for r in run["rows"]])
        line, = ax.plot(steps, returns, alpha=0.3, linewidth=0.8)
        ax.plot(steps, target.criterion.moving_average(returns), color=line.get_color(), linewidth=1.6,
                label=f"seed {run['seed']} ({target.window}-epoch average)")
    ax.axhline(target.threshold, color="black", linestyle="--", linewidth=1, label=f"target {target.threshold:g}")
    ax.set_xlabel("env steps")
    ax.set_ylabel("batch mean return")
    ax.set_title(f"{preset} ({PRESETS[preset].env_id})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
