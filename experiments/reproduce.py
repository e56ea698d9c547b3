"""Reproduce every preset's learning target: ``python -m experiments.reproduce`` (or ``make reproduce``).

Trains each preset on several seeds on the worker pool (``--jobs`` runs at a time, as a local sweep trains its
runs), then writes ``<out>/results.md`` (preset, seeds, env steps, final 5-epoch moving average of the batch
mean return, mean +- std over seeds, target reached, wall-clock) and one learning-curve PNG per preset under
``<out>/curves/``. The runs stay in ``<logdir>/<preset>/seed-<s>/`` as ordinary run folders. Run it again
with the same ``--logdir`` and it goes on where it stopped: finished runs are kept, stopped ones continue
from their last checkpoint, missing ones start.
"""
from __future__ import annotations

import datetime
import os
import platform
import sys

import numpy as np

from blocs.config import SEED_LIMIT
from blocs.criterion import WINDOW
from blocs.errors import SignalInterrupt, UsageError
from experiments import stopping
from experiments.cli import ArgumentParser, display_path, int_list

STOPPED = "stopped by {signal}; the completed epochs are kept: the same command continues"
"""What a stop by signal says."""
PROG = "python -m experiments.reproduce"
DEFAULT_SEEDS = (0, 1, 2)


def build_parser() -> ArgumentParser:
    from experiments.configs import PRESETS

    p = ArgumentParser(prog=PROG, description="Train every preset on several seeds; write a results table "
                                              "and learning curves.")
    p.add_argument("--presets", default=",".join(PRESETS), metavar="A,B",
                   help="comma-separated presets (default: all: %(default)s)")
    p.add_argument("--seeds", type=int_list, default=DEFAULT_SEEDS, metavar="0,1,2",
                   help="seeds of each preset (default: 0,1,2)")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="runs at a time, one worker process each (default: 1; wall-clock numbers are cleanest at 1)")
    p.add_argument("--epochs", type=int, metavar="N",
                   help="override every preset's epochs, for a quick look (the targets need the preset's own)")
    p.add_argument("--logdir", default=os.path.join("tb_logs", "reproduce"), metavar="DIR",
                   help="log root of the runs (default: tb_logs/reproduce)")
    p.add_argument("--out", default="docs", metavar="DIR",
                   help="where results.md and curves/ are written (default: docs)")
    return p


def parse_presets(text: str) -> list[str]:
    from experiments.configs import PRESETS, TARGETS

    names = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in names if name not in PRESETS]
    if not names or unknown:
        raise UsageError(f"unknown preset(s) {', '.join(unknown) or '(none given)'}; "
                         f"choose from {', '.join(PRESETS)}")
    untargeted = [name for name in names if name not in TARGETS]
    if untargeted:
        raise UsageError(f"preset(s) {', '.join(untargeted)} have no learning target in experiments.configs.TARGETS")
    return names


def run_specs(presets: list[str], seeds, logdir: str, epochs: int | None) -> list:
    """One run per preset and seed, in ``<logdir>/<preset>/seed-<s>/`` (every config validated)."""
    from experiments.configs import PRESETS
    from experiments.hparams import config_hparams
    from experiments.sweeps.grid import RunSpec

    specs = []
    for preset in presets:
        for seed in seeds:
            config = PRESETS[preset].replace(seed=seed, **({} if epochs is None else {"epochs": epochs}))
            specs.append(RunSpec(root=os.path.abspath(logdir), variant=preset, seed=seed, config=config.to_dict(),
                                 hparams={"variant": preset, **config_hparams(config)}))
    return specs


def train_all(specs: list, jobs: int) -> dict:
    """Train what is left of ``specs`` on the worker pool; {key: result}. UsageError naming the first run
    that failed; KeyboardInterrupt (their completed epochs kept) when stopped."""
    from experiments.sweeps.backends.local import LocalBackend
    from experiments.sweeps.display import Progress
    from experiments.sweeps.state import plan

    todo, kept = plan(specs)
    progress = Progress(len(specs))
    for key, state in kept.items():
        progress.kept(key, state)
    try:
        complete = LocalBackend(None).run(todo, jobs, progress) if todo else True
    finally:
        progress.close()
    failed = [result for result in progress.results.values() if result["status"] == "failed"]
    if failed:
        raise UsageError(f"training {failed[0]['key']} failed: {failed[0]['error']}")
    if not complete or any(result["status"] != "done" for result in progress.results.values()):
        raise SignalInterrupt  # runs stopped by Ctrl-C: a stop, as the signal's own
    return progress.results


def finished_run(spec, result: dict) -> dict:
    """A trained run as the summary reads it: its progress rows, and its wall-clock when trained now."""
    from experiments.runs import read_rows

    return {"preset": spec.variant, "seed": spec.seed, "run_dir": spec.run_dir, "rows": read_rows(spec.run_dir),
            "wall": result.get("wall_seconds")}


def summarize(preset: str, runs: list[dict]) -> dict:
    from experiments.configs import PRESETS, TARGETS, epoch_reaching

    target = TARGETS[preset]
    finals = [target.criterion.moving_average([r["return_mean"] for r in run["rows"]])[-1] for run in runs]
    reached = [epoch_reaching(run["rows"], target) for run in runs]
    return {
        "preset": preset, "env_id": PRESETS[preset].env_id, "target": target,
        "seeds": [run["seed"] for run in runs],
        "env_steps": float(np.mean([run["rows"][-1]["env_steps"] for run in runs])),
        "final_mean": float(np.mean(finals)), "final_std": float(np.std(finals)),
        "reached": reached,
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
        "an earlier invocation). Both are means over the seeds.", "",
        "| preset | env | target | seeds | env steps | final MA (mean ± std) | reached (epoch per seed) "
        "| train s | wall s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        target = s["target"]
        within = f" within {target.max_env_steps / 1e6:g}M steps" if target.max_env_steps else ""
        reached = ", ".join("–" if epoch is None else str(epoch) for epoch in s["reached"])
        hits = sum(epoch is not None for epoch in s["reached"])
        lines.append(
            f"| `{s['preset']}` | {s['env_id']} | ≥ {target.threshold:g}{within} | "
            f"{','.join(map(str, s['seeds']))} | {s['env_steps']:,.0f} | {s['final_mean']:.1f} ± {s['final_std']:.1f} "
            f"| {hits}/{len(s['reached'])}: {reached} | {s['train_seconds']:.0f} | "
            f"{'–' if s['wall'] is None else format(s['wall'], '.0f')} |")
    lines += ["", "Learning curves (batch mean return per epoch, one line per seed; the dashed line is the target):", ""]
    lines += [f"![{s['preset']}](curves/{s['preset']}.png)" for s in summaries]
    return "\n".join(lines) + "\n"


def plot_curves(preset: str, runs: list[dict], path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.configs import PRESETS, TARGETS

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


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    presets = parse_presets(args.presets)
    if not args.seeds or any(not 0 <= seed < SEED_LIMIT for seed in args.seeds):
        raise UsageError(f"--seeds must be integers >= 0 and < 2**63 (an int64), got {args.seeds}")
    if args.epochs is not None and args.epochs < 1:
        raise UsageError(f"--epochs must be >= 1, got {args.epochs}")
    if args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
    for flag, path in (("--out", args.out), ("--logdir", args.logdir)):  # before any run trains
        if os.path.exists(path) and not os.path.isdir(path):
            raise UsageError(f"{flag} {path!r} is a file, not a folder; pass a folder")
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        from blocs.commands import pip_install

        raise UsageError(f"the learning curves need matplotlib: {pip_install('matplotlib')}") from None
    specs = run_specs(presets, args.seeds, args.logdir, args.epochs)
    print(f"{len(specs)} runs ({len(presets)} presets x {len(args.seeds)} seeds), {args.jobs} at a time, "
          f"logs in {args.logdir}", flush=True)
    try:
        results = train_all(specs, args.jobs)
    except KeyboardInterrupt:
        print(f"stopped: the completed epochs are kept; {PROG} with the same flags continues", file=sys.stderr)
        return 130
    done = {(spec.variant, spec.seed): finished_run(spec, results[spec.key]) for spec in specs}
    curves = os.path.join(args.out, "curves")
    os.makedirs(curves, exist_ok=True)
    summaries = []
    for preset in presets:
        runs = [done[(preset, seed)] for seed in args.seeds]
        summaries.append(summarize(preset, runs))
        plot_curves(preset, runs, os.path.join(curves, f"{preset}.png"))
    given = sys.argv[1:] if argv is None else list(argv)
    command = " ".join([PROG, *given])
    path = os.path.join(args.out, "results.md")
    with open(path, "w", encoding="utf-8") as f:
        f.write(results_markdown(summaries, machine_description(), command, args.jobs))
    print(f"wrote {display_path(path)} and {len(presets)} curve(s) in {display_path(curves)}")
    return 0


def entry(argv: list[str] | None = None) -> int:
    """The command, ending in one line when a signal stops it (:mod:`experiments.stopping`)."""
    return stopping.entry(main, argv, PROG, STOPPED)


if __name__ == "__main__":
    sys.exit(entry())
