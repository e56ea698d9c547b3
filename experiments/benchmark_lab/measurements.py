"""What the benchmark times: (a) the vector env alone, (a') acting, (b) the collector, (c) training with its
loggers, each from a fresh env or agent; and the fastest of interleaved runs of all of them."""
from __future__ import annotations

import os
import resource
import sys
import time

import numpy as np

from blocs.envs import make_vector_env, step_failure
from blocs.errors import USER_ERRORS


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far (Linux reports kilobytes)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# --- (a) and (a'): ceilings -------------------------------------------------------------------------------
def bench_random(env_id: str, num_envs: int, env_steps: int, seed: int) -> dict:
    env = make_vector_env(env_id, num_envs)
    vector_steps = max(1, env_steps // num_envs)
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, env.single_action_space.n, size=(vector_steps, num_envs))
    env.reset(seed=seed)
    resets = 0
    done = np.zeros(num_envs, bool)
    start = time.perf_counter()
    try:
        for i in range(vector_steps):
            resets += int(done.sum())
            _, _, terminated, truncated, _ = env.step(actions[i])
            done = terminated | truncated
    except USER_ERRORS as exc:  # noqa: BLE001 - the env's code failed (a stop by signal goes through)
        raise step_failure(env, exc) from None
    seconds = time.perf_counter() - start
    env.close()
    data_steps = vector_steps * num_envs - resets
    return {"seconds": seconds, "vector_steps": vector_steps, "env_steps": data_steps,
            "autoreset_steps": resets, "steps_per_second": data_steps / seconds}


def bench_acting(config, env_steps: int) -> dict:
    from agents.trainer import Trainer

    with Trainer(config) as trainer:
        env, agent = trainer.env, trainer.agent
        n = config.num_envs
        vector_steps = max(1, env_steps // n)
        obs, _ = env.reset(seed=config.seed)
        agent.act(obs)  # first call pays one-off graph set-up
        resets = 0
        done = np.zeros(n, bool)
        start = time.perf_counter()
        for _ in range(vector_steps):
            resets += int(done.sum())
            actions = agent.act(obs)
            try:
                obs, _, terminated, truncated, _ = env.step(actions)
            except USER_ERRORS as exc:  # noqa: BLE001 - the env's code failed (a stop by signal goes through)
                raise step_failure(env, exc) from None
            done = terminated | truncated
        seconds = time.perf_counter() - start
    data_steps = vector_steps * n - resets
    return {"seconds": seconds, "vector_steps": vector_steps, "env_steps": data_steps,
            "steps_per_second": data_steps / seconds}


# --- (b) and (c): the project's collector and training loop -----------------------------------------------
def bench_collect(config, epochs: int) -> dict:
    from agents.trainer import Trainer

    with Trainer(config) as trainer:
        agent = trainer.agent
        agent.act(np.zeros((config.num_envs, trainer.collector.obs_dim), np.float32))
        steps = idle = vector = 0
        start = time.perf_counter()
        for _ in range(epochs):
            batch = trainer.collector.collect(trainer.acting(), config.batch_size)
            steps += batch.env_steps
            idle += batch.idle_steps
            vector += batch.vector_steps
        seconds = time.perf_counter() - start
    return {"seconds": seconds, "env_steps": steps, "idle_steps": idle, "vector_steps": vector,
            "steps_per_second": steps / seconds}


class _Timed:
    """Wraps a logging callback and adds up the seconds spent in it."""

    def __init__(self, callback):
        self.callback, self.seconds = callback, 0.0

    def __call__(self, row, summaries):
        start = time.perf_counter()
        self.callback(row, summaries)
        self.seconds += time.perf_counter() - start

    def close(self):
        self.callback.close()


def bench_train(config, epochs: int, logdir: str) -> dict:
    """``Trainer.train`` with the real loggers (console to nowhere, progress.csv, event file)."""
    from agents.trainer import Trainer
    from experiments.runs.logger import ConsolePrinter, ProgressCsv, TensorBoardWriter

    with Trainer(config) as trainer, open(os.devnull, "w") as null:
        os.makedirs(logdir, exist_ok=True)
        loggers = [_Timed(ConsolePrinter(epochs, stream=null, progress_bar=False)),
                   _Timed(ProgressCsv(os.path.join(logdir, "progress.csv"))),
                   _Timed(TensorBoardWriter(logdir, trainer.agent.graph, config.markdown_table()))]
        start = time.perf_counter()
        rows = trainer.train(epochs=epochs, callbacks=loggers)
        seconds = time.perf_counter() - start
        for logger in loggers:
            logger.close()
    steps = sum(r["batch_steps"] for r in rows)
    parts = {"sampling": sum(r["time_sampling"] for r in rows), "weights": sum(r["time_weights"] for r in rows),
             "update": sum(r["time_update"] for r in rows), "logging": sum(t.seconds for t in loggers)}
    parts["other"] = max(0.0, seconds - sum(parts.values()))
    return {"seconds": seconds, "epochs": epochs, "env_steps": steps,
            "idle_steps": sum(r["idle_steps"] for r in rows), "steps_per_second": steps / seconds,
            "seconds_per_epoch": seconds / epochs, "breakdown_seconds": parts,
            "final_return_mean": rows[-1]["return_mean"]}


def fastest_interleaved(tasks: dict, repeats: int) -> dict:
    """Run every measurement of ``tasks`` (key -> function returning a dict with ``seconds``) ``repeats``
    times, in rounds that each run all of them; keep the fastest run of each, with ``repeats`` added.

    Each run starts from a fresh env or agent with the same seed, so the runs of one measurement do the same
    work. Timing noise on a shared machine only ever adds time, and it comes in spells of seconds: taking the
    fastest run, from rounds spread over the whole benchmark, keeps one slow spell from deciding a number.
    """
    best = {}
    for round_ in range(repeats):
        for i, (key, measure) in enumerate(tasks.items()):
            print(f"round {round_ + 1}/{repeats}: measurement {i + 1}/{len(tasks)} {key}", file=sys.stderr, flush=True)
            run = measure()
            if key not in best or run["seconds"] < best[key]["seconds"]:
                best[key] = run
    return {key: {**run, "repeats": repeats} for key, run in best.items()}
