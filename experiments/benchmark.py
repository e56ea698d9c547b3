"""Where the time goes: ``python -m experiments.benchmark [--num-envs 1,16,25,32,64] [--json OUT.json]``.

Measures, in one process and back to back, for each sub-env count:

- (a)  the ceiling: the vector env stepping with random actions, no policy;
- (a') the acting ceiling: one in-graph ``sample_action`` call plus one vector step, nothing recorded;
- (b)  the collector with the policy: complete trajectories, padded batches, no learning;
- (c)  end-to-end training: sampling, weights, one update and all logging, per epoch;

and once:

- (d)  the one-``sess.run``-per-single-env-step design (one env, Python lists), written out below with the
  same graph pieces and hyperparameters, as the usual TF1 REINFORCE loop does it;
- the scaling of (c) with the batch size at each sub-env count, and the preset's full training run.

Throughput counts env steps that entered a batch only; sub-env steps that did not (autoreset steps, and
sub-envs idling while the others finish their trajectories) are reported as overhead.
"""
from __future__ import annotations

import json
import os
import platform
import resource
import sys
import tempfile
import time

import numpy as np

from blocs.errors import UsageError
from experiments.cli import ArgumentParser, add_config_arguments, config_from_args, int_list, run_main

PROG = "python -m experiments.benchmark"
DEFAULT_NUM_ENVS = (1, 16, 25, 32, 64)
SCALING_BATCH_SIZES = (5000, 20000, 80000)
SCALING_EPOCHS = 3
DEFAULT_REPEATS = 3
"""Every measurement runs this many times, in rounds over all of them (a fresh env or agent each time, same
seed); the fastest run of each counts."""


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Measure sampling and training speed against the env's own limit.")
    add_config_arguments(p, exclude=("num_envs",))
    p.set_defaults(epochs=10)
    p.add_argument("--num-envs", dest="num_envs_list", type=int_list, default=DEFAULT_NUM_ENVS, metavar="1,16,32",
                   help="sub-env counts to measure (default: %s)" % ",".join(map(str, DEFAULT_NUM_ENVS)))
    p.add_argument("--single-step-epochs", type=int, default=None, metavar="N",
                   help="epochs of the one-step-at-a-time design (d) (default: as --epochs)")
    p.add_argument("--full-run-epochs", type=int, default=None, metavar="N",
                   help="epochs of the preset's full training run (default: the preset's own; 0 skips it)")
    p.add_argument("--scaling", type=int_list, default=SCALING_BATCH_SIZES, metavar="5000,20000",
                   help="batch sizes of the scaling table (default: 5000,20000,80000; empty skips it)")
    p.add_argument("--repeats", type=int, default=DEFAULT_REPEATS, metavar="N",
                   help="run every measurement N times, in N rounds over all of them, and keep the fastest "
                        "(default: %d); the full run is measured once" % DEFAULT_REPEATS)
    p.add_argument("--json", metavar="OUT.json", help="also write every number to this file")
    return p


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far (Linux reports kilobytes)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# --- (a) and (a'): ceilings -------------------------------------------------------------------------------
def bench_random(env_id: str, num_envs: int, env_steps: int, seed: int) -> dict:
    from blocs.envs import make_vector_env

    env = make_vector_env(env_id, num_envs)
    vector_steps = max(1, env_steps // num_envs)
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, env.single_action_space.n, size=(vector_steps, num_envs))
    env.reset(seed=seed)
    resets = 0
    done = np.zeros(num_envs, bool)
    start = time.perf_counter()
    for i in range(vector_steps):
        resets += int(done.sum())
        _, _, terminated, truncated, _ = env.step(actions[i])
        done = terminated | truncated
    seconds = time.perf_counter() - start
    env.close()
    data_steps = vector_steps * num_envs - resets
    return {"seconds": seconds, "vector_steps": vector_steps, "env_steps": data_steps,
            "autoreset_steps": resets, "steps_per_second": data_steps / seconds}


def bench_acting(config, env_steps: int) -> dict:
    from agents import Trainer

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
            obs, _, terminated, truncated, _ = env.step(agent.act(obs))
            done = terminated | truncated
        seconds = time.perf_counter() - start
    data_steps = vector_steps * n - resets
    return {"seconds": seconds, "vector_steps": vector_steps, "env_steps": data_steps,
            "steps_per_second": data_steps / seconds}


# --- (b) and (c): the project's collector and training loop -----------------------------------------------
def bench_collect(config, epochs: int) -> dict:
    from agents import Trainer

    with Trainer(config) as trainer:
        agent = trainer.agent
        agent.act(np.zeros((config.num_envs, trainer.collector.obs_dim), np.float32))
        steps = idle = vector = 0
        start = time.perf_counter()
        for _ in range(epochs):
            batch = trainer.collector.collect(agent.act, config.batch_size)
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
    from agents import Trainer
    from blocs.logger import ConsolePrinter, ProgressCsv, TensorBoardWriter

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


def scaling_row(run: dict, num_envs: int, batch_size: int) -> dict:
    """One row of the scaling table from a (c) run of SCALING_EPOCHS epochs."""
    taken = run["env_steps"] + run["idle_steps"]
    return {"batch_size": batch_size, "num_envs": num_envs, "repeats": run["repeats"],
            "seconds_per_epoch": run["seconds_per_epoch"], "env_steps": run["env_steps"],
            "idle_steps": run["idle_steps"], "us_per_step": 1e6 * run["seconds"] / run["env_steps"],
            "us_per_step_taken": 1e6 * run["seconds"] / taken}


# --- (d): the one-sess.run-per-single-env-step design ---------------------------------------------------
def bench_single_step(config, epochs: int, default_session: bool = False) -> dict:
    """The usual TF1 loop: one env, one ``sess.run`` per env step, Python lists, then one update.

    ``default_session`` uses TF's default session options (inter-op thread pool), as such loops usually do;
    otherwise the agent's (ops in the caller's thread).
    Same network, loss and optimizer blocs and the same hyperparameters as the agent; only the sampling
    design differs: obs [None, obs_dim] fed one at a time, lists appended per step, reward-to-go per episode.
    """
    from blocs.callables import session_config
    from blocs.envs import make_env
    from blocs.networks import mlp
    from blocs.optimizer import adam_train_op
    from blocs.tf1 import tf, tf1

    env = make_env(config.env_id)
    obs_dim, n_act = env.observation_space.shape[0], int(env.action_space.n)
    graph = tf.Graph()
    with graph.as_default():
        tf1.set_random_seed(config.seed)
        obs_ph = tf1.placeholder(tf.float32, [None, obs_dim], name="obs")
        act_ph = tf1.placeholder(tf.int32, [None], name="act")
        w_ph = tf1.placeholder(tf.float32, [None], name="weights")
        with tf1.variable_scope("policy") as scope:
            logits = mlp(obs_ph, config.hidden_sizes, config.activation, n_act)
        variables = tf1.get_collection(tf1.GraphKeys.TRAINABLE_VARIABLES, scope=scope.name + "/")
        sample = tf.squeeze(tf1.random.categorical(logits, 1), axis=1)
        logp = tf.reduce_sum(tf.one_hot(act_ph, n_act) * tf.nn.log_softmax(logits), axis=1)
        loss = -tf.reduce_mean(logp * w_ph)
        train_op = adam_train_op(loss, variables, config.lr).train_op
        init = tf1.global_variables_initializer()
    sess = tf1.Session(graph=graph, config=None if default_session else session_config(config.tf_threads))
    sess.run(init)
    obs, _ = env.reset(seed=config.seed)
    total_steps = 0
    sampling = 0.0
    start = time.perf_counter()
    for _ in range(epochs):
        t0 = time.perf_counter()
        batch_obs, batch_act, batch_w, ep_rews = [], [], [], []
        while True:
            batch_obs.append(obs)
            action = int(sess.run(sample, {obs_ph: obs[None]})[0])
            obs, reward, terminated, truncated, _ = env.step(action)
            batch_act.append(action)
            ep_rews.append(reward)
            if terminated or truncated:
                batch_w += list(np.cumsum(ep_rews[::-1])[::-1])
                ep_rews = []
                obs, _ = env.reset()
                if len(batch_obs) >= config.batch_size:
                    break
        sampling += time.perf_counter() - t0
        sess.run(train_op, {obs_ph: np.array(batch_obs), act_ph: np.array(batch_act),
                            w_ph: np.array(batch_w, np.float32)})
        total_steps += len(batch_obs)
    seconds = time.perf_counter() - start
    sess.close()
    env.close()
    return {"seconds": seconds, "epochs": epochs, "env_steps": total_steps, "sampling_seconds": sampling,
            "steps_per_second": total_steps / seconds}


# --- the report ---------------------------------------------------------------------------------------
def _row(cells, widths):
    return "  ".join(f"{c:>{w}}" for c, w in zip(cells, widths))


def print_report(result: dict, out=None) -> None:
    """The report on ``out`` (default: ``sys.stdout`` at the time of the call, so a redirection applies)."""
    out = sys.stdout if out is None else out
    p = lambda line="": print(line, file=out)  # noqa: E731
    m = result["machine"]
    p(f"machine: {m['cpus']} CPUs, {m['platform']}, python {m['python']}, tensorflow {m['tensorflow']}, "
      f"gymnasium {m['gymnasium']}")
    c = result["config"]
    p(f"config: {c['env_id']}, batch {c['batch_size']} steps, {result['epochs']} epochs, hidden {c['hidden_sizes']}, "
      f"lr {c['lr']}; every measurement the fastest of {result.get('repeats', 1)} run(s)")
    p()
    head = ["sub-envs", "(a) random", "(a') acting", "(b) collect", "(c) train", "idle %", "c/a", "c/a'",
            "s/epoch"]
    widths = [8, 11, 11, 11, 11, 6, 5, 5, 7]
    p("env steps per second (steps that entered a batch)")
    p(_row(head, widths))
    for r in result["per_num_envs"]:
        tr = r["train"]
        idle = 100.0 * tr["idle_steps"] / max(1, tr["idle_steps"] + tr["env_steps"])
        p(_row([r["num_envs"], f"{r['random']['steps_per_second']:,.0f}", f"{r['acting']['steps_per_second']:,.0f}",
                f"{r['collect']['steps_per_second']:,.0f}", f"{tr['steps_per_second']:,.0f}", f"{idle:.0f}",
                f"{r['ratio_train_random']:.2f}", f"{r['ratio_train_acting']:.2f}",
                f"{tr['seconds_per_epoch']:.3f}"], widths))
    d = result["single_step"]
    best = result["best"]
    p()
    p(f"(d) one sess.run per single env step: {d['steps_per_second']:,.0f} env steps/s "
      f"({d['epochs']} epochs, {d['seconds']:.1f} s) with the agent's session options; "
      f"{result['single_step_default_session']['steps_per_second']:,.0f} with TF's default options")
    p(f"best sub-env count for (c): {best['num_envs']}: {best['train_steps_per_second']:,.0f} env steps/s = "
      f"{best['ratio_train_single_step']:.1f}x (d) ({best['ratio_train_single_step_default_session']:.1f}x with "
      f"default options), {best['ratio_train_acting']:.0%} of (a'), "
      f"{best['ratio_train_random']:.0%} of (a)")
    idle = best.get("idle_share")
    if idle is not None:
        p(f"(c)/(a') = {best['ratio_train_acting']:.2f} = (1 - idle {idle:.2f}) x {best['ratio_train_acting_steps_taken']:.2f}: "
          f"the share of (c)'s sub-env steps that entered a batch, times (c) counting every sub-env step it took over (a')")
    parts = best["breakdown_seconds"]
    total = sum(parts.values())
    p("epoch time at that count: " + ", ".join(f"{k} {v / total:.0%}" for k, v in parts.items()) +
      f" (update + logging {(parts['update'] + parts['logging']) / total:.0%})")
    if result["scaling"]:
        p()
        p(f"scaling of (c) with the batch size ({SCALING_EPOCHS} epochs from a fresh agent; 'vs first': cost per "
          f"step over the first batch size's at the same sub-env count)")
        widths = [8, 8, 9, 11, 6, 13, 9, 15, 9]
        p(_row(["sub-envs", "batch", "s/epoch", "env steps", "idle %", "us per step", "vs first", "us per step taken",
                "vs first"], widths))
        for s in result["scaling"]:
            idle = 100.0 * s["idle_steps"] / max(1, s["idle_steps"] + s["env_steps"])
            p(_row([s["num_envs"], s["batch_size"], f"{s['seconds_per_epoch']:.3f}", s["env_steps"], f"{idle:.0f}",
                    f"{s['us_per_step']:.2f}", f"{s['relative_cost_per_step']:.2f}",
                    f"{s['us_per_step_taken']:.2f}", f"{s['relative_cost_per_step_taken']:.2f}"], widths))
    if result.get("full_run"):
        f = result["full_run"]
        p()
        p(f"full run, preset settings ({f['num_envs']} sub-envs, {f['epochs']} epochs): {f['seconds']:.2f} s of "
          f"training (imports and graph building excluded), {f['steps_per_second']:,.0f} env steps/s, "
          f"final batch mean return {f['final_return_mean']:.1f}")
    p(f"peak memory (RSS): {result['peak_rss_mb']:.0f} MB")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    base = config_from_args(args)
    if not args.num_envs_list or min(args.num_envs_list) < 1:
        raise UsageError("--num-envs needs one or more sub-env counts, each >= 1 (e.g. 1,16,32)")
    for n in args.num_envs_list:
        base.replace(num_envs=n)  # validates each count as a config would
    epochs = base.epochs
    repeats = args.repeats
    if repeats < 1:
        raise UsageError(f"invalid --repeats {repeats}: must be >= 1")
    single_epochs = args.single_step_epochs if args.single_step_epochs is not None else epochs
    from experiments.configs import get_preset
    full_epochs = args.full_run_epochs if args.full_run_epochs is not None else get_preset(args.config).epochs
    if args.json:
        folder = os.path.dirname(os.path.abspath(args.json))
        if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
            raise UsageError(f"--json {args.json}: folder {folder!r} does not exist or is not writable")
    from blocs.envs import resolve_env_id
    resolve_env_id(base.env_id)  # a bad env id is a usage error before anything runs

    import gymnasium

    from blocs.tf1 import tf

    result = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
                          "tensorflow": tf.__version__, "gymnasium": gymnasium.__version__},
              "config": base.to_dict(), "epochs": epochs, "repeats": repeats, "per_num_envs": []}
    ceiling_steps = base.batch_size * epochs
    with tempfile.TemporaryDirectory() as tmp:
        # Every measurement, keyed by where it goes in the result; each one starts from a fresh env or agent.
        tasks = {}
        for n in args.num_envs_list:
            config = base.replace(num_envs=n)
            tasks[(n, "random")] = lambda n=n: bench_random(base.env_id, n, ceiling_steps, base.seed)
            tasks[(n, "acting")] = lambda config=config: bench_acting(config, ceiling_steps)
            tasks[(n, "collect")] = lambda config=config: bench_collect(config, epochs)
            tasks[(n, "train")] = lambda config=config: bench_train(config, epochs, tempfile.mkdtemp(dir=tmp))
        tasks["single_step"] = lambda: bench_single_step(base, single_epochs)
        tasks["single_step_default_session"] = lambda: bench_single_step(base, single_epochs, default_session=True)
        for n in args.num_envs_list:
            for size in args.scaling:
                config = base.replace(num_envs=n, batch_size=size)
                tasks[(n, "scaling", size)] = lambda config=config: bench_train(config, SCALING_EPOCHS,
                                                                                tempfile.mkdtemp(dir=tmp))
        measured = fastest_interleaved(tasks, repeats)
        for n in args.num_envs_list:
            entry = {"num_envs": n, **{part: measured[(n, part)] for part in ("random", "acting", "collect", "train")}}
            entry["ratio_train_random"] = entry["train"]["steps_per_second"] / entry["random"]["steps_per_second"]
            entry["ratio_train_acting"] = entry["train"]["steps_per_second"] / entry["acting"]["steps_per_second"]
            result["per_num_envs"].append(entry)
        result["single_step"] = measured["single_step"]
        result["single_step_default_session"] = measured["single_step_default_session"]
        best = max(result["per_num_envs"], key=lambda e: e["train"]["steps_per_second"])
        result["best"] = {
            "num_envs": best["num_envs"], "train_steps_per_second": best["train"]["steps_per_second"],
            "ratio_train_single_step": best["train"]["steps_per_second"] / result["single_step"]["steps_per_second"],
            "ratio_train_single_step_default_session":
                best["train"]["steps_per_second"] / result["single_step_default_session"]["steps_per_second"],
            "ratio_train_acting": best["ratio_train_acting"], "ratio_train_random": best["ratio_train_random"],
            "breakdown_seconds": best["train"]["breakdown_seconds"]}
        taken = best["train"]["env_steps"] + best["train"]["idle_steps"]
        result["best"]["idle_share"] = best["train"]["idle_steps"] / taken
        result["best"]["ratio_train_acting_steps_taken"] = best["ratio_train_acting"] / (1 - result["best"]["idle_share"])
        result["scaling"] = []
        for n in args.num_envs_list:
            rows = [scaling_row(measured[(n, "scaling", size)], n, size) for size in args.scaling]
            for s in rows:
                s["relative_cost_per_step"] = s["us_per_step"] / rows[0]["us_per_step"]
                s["relative_cost_per_step_taken"] = s["us_per_step_taken"] / rows[0]["us_per_step_taken"]
            result["scaling"] += rows
        if full_epochs > 0:
            print(f"measuring the full {full_epochs}-epoch run ...", file=sys.stderr, flush=True)
            full = bench_train(base.replace(epochs=full_epochs), full_epochs, os.path.join(tmp, "full"))
            result["full_run"] = {"num_envs": base.num_envs, **full}
    result["peak_rss_mb"] = peak_rss_mb()
    print_report(result)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(result, f, indent=2)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main, prog=PROG))
