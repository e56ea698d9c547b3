"""Learning curves drawn and tabled: the PNG of the variants' mean curves with their bands, the markdown
and CSV summary tables."""
from __future__ import annotations

import csv
import math

import numpy as np

from blocs.criterion import WINDOW
from experiments.curves.confidence import mean_and_ci
from experiments.curves.discovery import Run
from experiments.curves.statistics import MIN_SEED_FRACTION, common_grid, curves, solve_statistics, solved_env_steps

FIGURE_INCHES = (8.0, 5.0)
DPI = 100
"""The PNG is FIGURE_INCHES * DPI pixels: 800 x 500."""


def _number(value: float, digits: int = 0) -> str:
    if not math.isfinite(value):
        return "not reached" if value == math.inf else "-"
    return f"{value:,.{digits}f}" if digits else f"{value:,.0f}"


def _steps(value: float) -> str:
    return "not solved" if value == math.inf else f"{value:,.0f}"


def markdown_table(rows: list[dict], metric: str, goal: float | None, window: int = WINDOW) -> str:
    head = ["variant", "seeds", f"{metric}, last {window} epochs (mean ± 95% CI)"]
    if goal is not None:
        head += [f"epochs to {goal:g} (median)", f"env steps to {goal:g} (median)", "seeds reaching it"]
    solve = all("solved_median" in row for row in rows)
    if solve:
        head += ["env steps to solve (median / max)", "seeds solved"]
    where = any("ran_on" in row for row in rows)
    if where:
        head.append("ran on")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        ci = f" ± {row['final_ci95']:.1f}" if math.isfinite(row["final_ci95"]) else ""
        cells = [row["variant"], str(row["seeds"]), f"{row['final_mean']:.1f}{ci}"]
        if goal is not None:
            cells += [_number(row["epochs_to_goal"]), _number(row["env_steps_to_goal"]),
                      f"{row['reached']}/{row['seeds']}"]
        if solve:
            cells += [f"{_steps(row['solved_median'])} / {_steps(row['solved_max'])}",
                      f"{row['solved']}/{row['seeds']}"]
        if where:
            cells.append(row.get("ran_on", "?"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_csv(path: str, rows: list[dict], metric: str, goal: float | None, window: int = WINDOW) -> None:
    fields = ["variant", "seeds", "metric", "window", "final_mean", "final_ci95"]
    if goal is not None:
        fields += ["goal", "epochs_to_goal", "env_steps_to_goal", "reached"]
    if all("solved_median" in row for row in rows):
        fields += ["solved_median", "solved_max", "solved"]
    if any("ran_on" in row for row in rows):
        fields.append("ran_on")
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=fields, lineterminator="\n", extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({**row, "metric": metric, "window": window, "goal": goal})


def draw(path: str, variants: dict[str, list[Run]], metric: str, x: str, goal: float | None, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")  # files only, no display needed
    import matplotlib.pyplot as plt

    all_runs = [r for runs in variants.values() for r in runs]
    grid = common_grid(all_runs, x)
    fig, ax = plt.subplots(figsize=FIGURE_INCHES, dpi=DPI)
    for variant, runs in variants.items():
        mean, half, count = mean_and_ci(curves(runs, metric, x, grid))
        thin = count < max(1, math.ceil(MIN_SEED_FRACTION * len(runs)))
        mean, half = np.where(thin, np.nan, mean), np.where(thin, np.nan, half)
        line, = ax.plot(grid, mean, label=f"{variant} ({len(runs)} seeds)", linewidth=1.5)
        ax.fill_between(grid, mean - half, mean + half, color=line.get_color(), alpha=0.2, linewidth=0)
    if goal is not None:
        ax.axhline(goal, color="grey", linestyle="--", linewidth=1, label=f"goal {goal:g}")
    ax.set_xlabel("env steps" if x == "env_steps" else "epoch")
    ax.set_ylabel(metric)
    ax.set_title(f"{title}: mean over seeds, 95% t-interval band")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def draw_solve(path: str, variants: dict[str, list[Run]], title: str) -> None:
    """Env steps to solve (Gym's criterion) per variant: a dot per seed, a bar at the median; a seed that
    never solved is drawn above the others at "not solved"."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    solved = {variant: [solved_env_steps(r.columns) for r in runs] for variant, runs in variants.items()}
    done = [s for seeds in solved.values() for s in seeds if s is not None]
    ceiling = 1.1 * max(done) if done else 1.0
    fig, ax = plt.subplots(figsize=(FIGURE_INCHES[0], 0.6 + 0.45 * max(3, len(solved))), dpi=DPI)
    for y, (variant, seeds) in enumerate(solved.items()):
        xs = [ceiling if s is None else s for s in seeds]
        ax.scatter(xs, [y] * len(xs), s=18, alpha=0.6, color="tab:blue", zorder=3)
        median = solve_statistics(seeds)["solved_median"]
        if math.isfinite(median):
            ax.plot([median, median], [y - 0.3, y + 0.3], color="black", linewidth=2, zorder=4)
    ax.axvline(ceiling, color="grey", linestyle=":", linewidth=1)
    ax.text(ceiling, len(solved) - 0.4, " not solved", fontsize="small", va="bottom", ha="center")
    ax.set_yticks(range(len(solved)), list(solved))
    ax.set_ylim(-0.7, len(solved) - 0.3)
    ax.set_xlim(0, ceiling * 1.05)
    ax.set_xlabel("env steps to solve (mean of the last 100 episodes reaches the env's threshold)")
    ax.set_title(f"{title}: each seed, and the median (bar)")
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
