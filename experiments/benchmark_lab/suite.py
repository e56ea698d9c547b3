"""The whole benchmark: every measurement planned (keyed by where it goes in the result), run in interleaved
rounds, and gathered into the result the report and ``--json`` show."""
from __future__ import annotations

import os
import platform
import sys
import tempfile

import gymnasium

from experiments.benchmark_lab.measurements import (bench_acting, bench_collect, bench_random, bench_train,
                                                    fastest_interleaved, peak_rss_mb)
from experiments.benchmark_lab.single_step import bench_single_step

SCALING_EPOCHS = 3
PARTS = ("random", "acting", "collect", "train")
"""The measurements made at every sub-env count: (a), (a'), (b) and (c)."""


def machine() -> dict:

    from blocs.tf1 import tf

    return {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
            "tensorflow": tf.__version__, "gymnasium": gymnasium.__version__}


def plan(base, num_envs_list, scaling, single_epochs: int, tmp: str) -> dict:
    """Every measurement, keyed by where it goes in the result; each one starts from a fresh env or agent."""
    epochs = base.epochs
    ceiling_steps = base.batch_size * epochs
    tasks = {}
    for n in num_envs_list:
        config = base.replace(num_envs=n)
        tasks[(n, "random")] = lambda n=n: bench_random(base.env_id, n, ceiling_steps, base.seed)
        tasks[(n, "acting")] = lambda config=config: bench_acting(config, ceiling_steps)
        tasks[(n, "collect")] = lambda config=config: bench_collect(config, epochs)
        tasks[(n, "train")] = lambda config=config: bench_train(config, epochs, tempfile.mkdtemp(dir=tmp))
    tasks["single_step"] = lambda: bench_single_step(base, single_epochs)
    tasks["single_step_default_session"] = lambda: bench_single_step(base, single_epochs, default_session=True)
    for n in num_envs_list:
        for size in scaling:
            config = base.replace(num_envs=n, batch_size=size)
            tasks[(n, "scaling", size)] = lambda config=config: bench_train(config, SCALING_EPOCHS,
                                                                            tempfile.mkdtemp(dir=tmp))
    return tasks


def per_num_envs(measured: dict, num_envs_list) -> list[dict]:
    """One entry per sub-env count: (a), (a'), (b), (c) and (c)'s throughput over (a)'s and (a')'s."""
    entries = []
    for n in num_envs_list:
        entry = {"num_envs": n, **{part: measured[(n, part)] for part in PARTS}}
        entry["ratio_train_random"] = entry["train"]["steps_per_second"] / entry["random"]["steps_per_second"]
        entry["ratio_train_acting"] = entry["train"]["steps_per_second"] / entry["acting"]["steps_per_second"]
        entries.append(entry)
    return entries


def best_count(entries: list[dict], single_step: dict, single_step_default_session: dict) -> dict:
    """The sub-env count where (c) is fastest, against (d), (a') and (a), and where its epoch time goes."""
    best = max(entries, key=lambda e: e["train"]["steps_per_second"])
    train = best["train"]
    out = {
        "num_envs": best["num_envs"], "train_steps_per_second": train["steps_per_second"],
        "ratio_train_single_step": train["steps_per_second"] / single_step["steps_per_second"],
        "ratio_train_single_step_default_session":
            train["steps_per_second"] / single_step_default_session["steps_per_second"],
        "ratio_train_acting": best["ratio_train_acting"], "ratio_train_random": best["ratio_train_random"],
        "breakdown_seconds": train["breakdown_seconds"]}
    out["idle_share"] = train["idle_steps"] / (train["env_steps"] + train["idle_steps"])
    out["ratio_train_acting_steps_taken"] = best["ratio_train_acting"] / (1 - out["idle_share"])
    return out


def scaling_row(run: dict, num_envs: int, batch_size: int) -> dict:
    """One row of the scaling table from a (c) run of SCALING_EPOCHS epochs."""
    taken = run["env_steps"] + run["idle_steps"]
    return {"batch_size": batch_size, "num_envs": num_envs, "repeats": run["repeats"],
            "seconds_per_epoch": run["seconds_per_epoch"], "env_steps": run["env_steps"],
            "idle_steps": run["idle_steps"], "us_per_step": 1e6 * run["seconds"] / run["env_steps"],
            "us_per_step_taken": 1e6 * run["seconds"] / taken}


def scaling_table(measured: dict, num_envs_list, scaling) -> list[dict]:
    """The scaling rows, each with its cost per step over the first batch size's at the same sub-env count."""
    table = []
    for n in num_envs_list:
        rows = [scaling_row(measured[(n, "scaling", size)], n, size) for size in scaling]
        for s in rows:
            s["relative_cost_per_step"] = s["us_per_step"] / rows[0]["us_per_step"]
            s["relative_cost_per_step_taken"] = s["us_per_step_taken"] / rows[0]["us_per_step_taken"]
        table += rows
    return table


def run(base, num_envs_list, scaling, single_epochs: int, full_epochs: int, repeats: int) -> dict:
    """Every measurement, the fastest of ``repeats`` interleaved runs each, then the preset's full run once
    (``full_epochs`` = 0 skips it): the result, with the peak memory at the end."""
    result = {"machine": machine(), "config": base.to_dict(), "epochs": base.epochs, "repeats": repeats}
    with tempfile.TemporaryDirectory() as tmp:
        measured = fastest_interleaved(plan(base, num_envs_list, scaling, single_epochs, tmp), repeats)
        result["per_num_envs"] = per_num_envs(measured, num_envs_list)
        result["single_step"] = measured["single_step"]
        result["single_step_default_session"] = measured["single_step_default_session"]
        result["best"] = best_count(result["per_num_envs"], result["single_step"],
                                    result["single_step_default_session"])
        result["scaling"] = scaling_table(measured, num_envs_list, scaling)
        if full_epochs > 0:
            print(f"measuring the full {full_epochs}-epoch run ...", file=sys.stderr, flush=True)
            full = bench_train(base.replace(epochs=full_epochs), full_epochs, os.path.join(tmp, "full"))
            result["full_run"] = {"num_envs": base.num_envs, **full}
    result["peak_rss_mb"] = peak_rss_mb()
    return result
