"""What the lab writes: the console table, ``variance.csv``, ``variance.json``, ``variance.png`` and one
TensorBoard run per estimator."""
from __future__ import annotations

import csv
import json
import math
import os
from typing import Sequence

from experiments.variance_lab.estimators import REFERENCE
from experiments.variance_lab.statistics import BIAS_KEYS

CSV_COLUMNS = (("train_epochs", "estimator", "unbiased", "return_mean", "trajectories_mean", "batches",
                "parameters", "mean_norm", "norm_of_mean", "total_variance", "variance_ratio", "variance_ratio_se",
                "variance_ratio_low", "variance_ratio_high", "cosine", "bias_reference")
               + tuple(f"{key}_vs_ref" for key in BIAS_KEYS) + tuple(f"{key}_vs_full" for key in BIAS_KEYS)
               + ("value_explained_variance",))

TABLE_COLUMNS = (  # (key, header, width, format)
    ("estimator", "estimator", 16, "s"), ("mean_norm", "mean |g|", 8, ".3g"),
    ("total_variance", "total var", 9, ".4g"), ("variance_ratio", "var/full", 8, ".3f"),
    ("variance_ratio_se", "+-", 5, ".3f"), ("cosine", "cos", 5, ".3f"),
    ("shift_vs_ref", "shift", 7, ".2%"), ("shift_se_vs_ref", "+-", 6, ".2%"), ("z_along_vs_ref", "z", 5, ".1f"),
    ("p_bonferroni_vs_ref", "p_bonf", 7, ".2g"), ("moved_vs_ref", "moved", 5, "s"),
    ("z_along_vs_full", "z full", 6, ".1f"), ("moved_vs_full", "moved", 5, "s"),
)


def format_table(rows: Sequence[dict]) -> str:
    """The aligned console table: variance against ``full``, then the bias check against the unbiased
    reference (shift along the gradient, its z, the per-component Bonferroni p, the verdict) and against
    ``full`` (z and verdict)."""
    header = "  ".join(f"{head:<{w}}" if key == "estimator" else f"{head:>{w}}" for key, head, w, _ in TABLE_COLUMNS)
    lines = [header, "-" * len(header)]
    for row in rows:
        cells = []
        for key, _, width, fmt in TABLE_COLUMNS:
            value = row[key]
            if key.startswith("moved"):
                reference = row["bias_reference"] if key.endswith("_ref") else REFERENCE
                text = "-" if row["estimator"] == reference else ("yes" if value else "no")
                cells.append(f"{text:>{width}}")
            elif key == "estimator":
                cells.append(f"{value + ('' if row['unbiased'] else ' *'):<{width}}")
            elif isinstance(value, float) and math.isnan(value):
                cells.append(f"{'-':>{width}}")
            else:
                cells.append(f"{value:>{width}{fmt}}")
        lines.append("  ".join(cells))
    return "\n".join(lines)


def write_csv(path: str, rows: Sequence[dict]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(CSV_COLUMNS)
        for row in rows:
            writer.writerow([repr(row[c]) if isinstance(row[c], float) else row[c] for c in CSV_COLUMNS])


def plot(path: str, rows: Sequence[dict], title: str) -> None:
    """Variance ratio to ``full`` per estimator (log scale), one bar group per K, bootstrap 95% intervals."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = sorted({r["train_epochs"] for r in rows})
    names = list(dict.fromkeys(r["estimator"] for r in rows))
    width = 0.8 / len(epochs)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.0 * len(names) + 2), 4.5))
    for j, k in enumerate(epochs):
        by_name = {r["estimator"]: r for r in rows if r["train_epochs"] == k}
        xs = [i + (j - (len(epochs) - 1) / 2) * width for i, name in enumerate(names) if name in by_name]
        picked = [by_name[name] for name in names if name in by_name]
        heights = [r["variance_ratio"] for r in picked]
        errors = [[r["variance_ratio"] - r["variance_ratio_low"] for r in picked],
                  [r["variance_ratio_high"] - r["variance_ratio"] for r in picked]]
        ax.bar(xs, heights, width, yerr=errors, capsize=3, label=f"K = {k} training epochs")
    ax.axhline(1.0, color="black", linewidth=0.8)
    ax.set_yscale("log")
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names, rotation=30, ha="right")
    ax.set_ylabel("total variance / total variance of full")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def tensorboard_scalars(row: dict) -> dict:
    return {"variance/total": row["total_variance"], "variance/ratio_to_full": row["variance_ratio"],
            "gradient/mean_norm": row["mean_norm"], "gradient/cosine_to_full": row["cosine"],
            "bias/shift_along_gradient": 0.0 if math.isnan(row["shift_vs_ref"]) else row["shift_vs_ref"],
            "bias/z_along_gradient": 0.0 if math.isnan(row["z_along_vs_ref"]) else row["z_along_vs_ref"],
            "returns/average": row["return_mean"]}


def write_results(out_dir: str, command: str, args, config, estimators, rows: Sequence[dict]) -> None:
    """Every file of the lab in ``out_dir``: ``variance.csv``, ``variance.json`` (with ``command``, the config
    and the lab's flags), ``variance.png`` and one TensorBoard run per estimator."""
    from blocs.summaries import python_scalars
    from experiments.runs.logger import TensorBoardWriter

    write_csv(os.path.join(out_dir, "variance.csv"), rows)
    with open(os.path.join(out_dir, "variance.json"), "w", encoding="utf-8") as f:
        json.dump({"command": command,
                   "config": config.to_dict(), "train_epochs": list(args.train_epochs), "batches": args.batches,
                   "value_warmup": args.value_warmup, "estimators": [e.name for e in estimators],
                   "rows": [{key: None if isinstance(value, float) and math.isnan(value) else value
                             for key, value in row.items()} for row in rows]},
                  f, indent=2, allow_nan=False)
    title = (f"{config.env_id}, batches of >= {config.batch_size} steps, M = {args.batches}, seed {config.seed}; "
             f"bars: bootstrap 95%")
    plot(os.path.join(out_dir, "variance.png"), rows, title)
    for e in estimators:
        writer = TensorBoardWriter(os.path.join(out_dir, e.name))
        for row in rows:
            if row["estimator"] == e.name:
                writer({"epoch": row["train_epochs"]}, [python_scalars(tensorboard_scalars(row))])
        writer.close()
