"""Many seeds, many settings: ``python -m experiments.sweep --config essay-cartpole --seeds 0-9``.

The preset (with any config flag applied to every run), times the ``--grid`` values, times the seeds, gives
the runs. Each is a normal training run in its own process, with its own run folder
``<logdir>/<sweep>/<variant>/seed-<s>/``, so TensorBoard and ``experiments.plot`` compare them directly.
``--backend local`` (default) runs them on a pool of spawned processes on this machine; ``--backend ray``
hands them to Ray Tune, one trial each, on a cluster (``--ray-address`` or ``RAY_ADDRESS``) or on a local
Ray that is started and stopped for the sweep.
"""
from __future__ import annotations

import dataclasses
import datetime
import itertools
import json
import os
import signal
import socket
import sys
import time
import traceback

from blocs.config import Config
from blocs.errors import UsageError
from experiments.cli import ArgumentParser, add_config_arguments, config_from_args, display_path, folder_name, \
    folder_path, run_main

PROG = "python -m experiments.sweep"
SWEEP_FILE = "sweep.json"
CONSOLE_FILE = "console.log"
"""Each run's console table and any error, in its run folder (runs of a sweep do not print to the terminal)."""
NO_GRID_VARIANT = "base"
"""Variant folder name of a sweep without ``--grid``."""
FLAG_ALIASES = {"env": "env_id", "hidden": "hidden_sizes"}
"""``--grid`` accepts the config field names and these flag spellings."""
NOT_IN_GRID = ("name", "seed")
MAX_RUNS = 10_000
"""The most runs one sweep may have (seeds x grid combinations); more is refused before anything is built."""


# --- what to run ---------------------------------------------------------------------------------------------
def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0-4,7"`` -> ``(0, 1, 2, 3, 4, 7)``; each seed once, in the given order; at most :data:`MAX_RUNS`
    seeds (counted before any list is built)."""
    from blocs.config import INT64_MAX

    ranges = []
    try:
        for part in (p.strip() for p in text.split(",")):
            if not part:
                continue
            first, dash, last = part.partition("-")
            low, high = int(first), int(last) if dash else int(first)
            if low < 0 or high < low:
                raise ValueError
            ranges.append((low, high))
    except ValueError:
        raise UsageError(f"--seeds {text!r}: expected seeds >= 0 such as 0-9 or 0,3,5-7") from None
    if not ranges:
        raise UsageError("--seeds is empty; give seeds such as 0-9")
    if max(high for _, high in ranges) > INT64_MAX:
        raise UsageError(f"--seeds {text!r}: seeds must be below 2**63 (they seed int64 random streams)")
    if sum(high - low + 1 for low, high in ranges) > MAX_RUNS:
        raise UsageError(f"--seeds {text!r}: more than {MAX_RUNS:,} seeds; a sweep has at most {MAX_RUNS:,} runs")
    seeds: dict[int, None] = {}
    for low, high in ranges:
        seeds.update(dict.fromkeys(range(low, high + 1)))
    return tuple(seeds)


def check_run_count(seeds, grid) -> int:
    """The number of runs (grid combinations x seeds); UsageError past :data:`MAX_RUNS`, before any is built."""
    count = len(seeds)
    for _, values in grid:
        count *= len(values)
    if count > MAX_RUNS:
        sizes = " x ".join([str(len(values)) for _, values in grid] + [f"{len(seeds)} seed(s)"])
        raise UsageError(f"the sweep would have {count:,} runs ({sizes}); at most {MAX_RUNS:,} are allowed: give "
                         f"fewer seeds or grid values")
    return count


def check_envs(specs) -> None:
    """Make each distinct env of the sweep once, as training will (id, import, spaces): UsageError first."""
    from experiments import runs

    for env_id in dict.fromkeys(spec.config["env_id"] for spec in specs):
        runs.check_env(env_id)


def _parse_value(field: dataclasses.Field, text: str):
    kind = field.type
    if kind == "bool":
        lowered = text.lower()
        if lowered not in ("true", "false", "1", "0", "yes", "no"):
            raise ValueError("expected true or false")
        return lowered in ("true", "1", "yes")
    if kind == "int":
        return int(text)
    if kind == "float":
        return float(text)
    if kind == "tuple[int, ...]":
        return tuple(int(part) for part in text.split("x"))
    return text


def parse_grid(items: list[str]) -> list[tuple[str, list[tuple[str, object]]]]:
    """``["lr=0.01,0.02"]`` -> ``[("lr", [("0.01", 0.01), ("0.02", 0.02)])]``: field, then (text, value) pairs.

    Layer sizes are written ``64x64`` (commas separate the values).
    """
    fields = {f.name: f for f in dataclasses.fields(Config)}
    grid: list[tuple[str, list[tuple[str, object]]]] = []
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip().lstrip("-")
        name = FLAG_ALIASES.get(key, key.replace("-", "_"))
        if not sep or not key:
            raise UsageError(f"--grid {item!r}: expected key=value1,value2 such as lr=0.01,0.02")
        if name in NOT_IN_GRID:
            raise UsageError(f"--grid {item!r}: {name} cannot be swept"
                             + ("; give the seeds with --seeds" if name == "seed" else ""))
        if name not in fields:
            known = ", ".join(sorted(set(fields) - set(NOT_IN_GRID)))
            raise UsageError(f"--grid {item!r}: unknown config field {key!r}; known: {known}")
        if name in (g[0] for g in grid):
            raise UsageError(f"--grid {item!r}: {name} is given twice; list all its values in one --grid")
        parsed = []
        for text in (v.strip() for v in values.split(",")):
            if not text:
                continue
            if "/" in text or "\\" in text:
                raise UsageError(f"--grid {item!r}: values become folder names and cannot contain '/'")
            try:
                parsed.append((text, _parse_value(fields[name], text)))
            except ValueError as exc:
                raise UsageError(f"--grid {item!r}: bad value {text!r} for {name} ({exc})") from None
        if not parsed:
            raise UsageError(f"--grid {item!r}: no values; give them as {key}=value1,value2")
        grid.append((name, parsed))
    return grid


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a sweep; plain data, so it crosses process (and machine) boundaries."""

    root: str
    """Absolute path of the sweep folder."""
    variant: str
    seed: int
    config: dict
    hparams: dict

    @property
    def key(self) -> str:
        return f"{self.variant}/seed-{self.seed}"

    @property
    def run_dir(self) -> str:
        return os.path.join(self.root, self.variant, f"seed-{self.seed}")


def expand(base: Config, grid, seeds, root: str, name: str) -> list[RunSpec]:
    """Preset x grid x seeds, every config validated (ConfigError names the first bad one)."""
    from experiments.hparams import config_hparams

    specs = []
    keys = [key for key, _ in grid]
    for combo in itertools.product(*(values for _, values in grid)):
        variant = ",".join(f"{key}={text}" for key, (text, _) in zip(keys, combo)) or NO_GRID_VARIANT
        changes = {key: value for key, (_, value) in zip(keys, combo)}
        for seed in seeds:
            config = base.replace(name=name, seed=seed, **changes)
            hparams = {k: v for k, v in config_hparams(config).items() if k != "name"}
            specs.append(RunSpec(root=root, variant=variant, seed=seed, config=config.to_dict(),
                                 hparams={"variant": variant, **hparams}))
    return specs


# --- one run, in its own process -----------------------------------------------------------------------------
def _interrupt_once(signum, frame):
    """The first Ctrl-C stops the run (its completed epochs are kept); later ones are ignored while it saves."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


def execute(spec: RunSpec) -> dict:
    """Train one run into its folder; never raises: the result says done, interrupted or failed (and why)."""
    started = time.monotonic()
    result = {"key": spec.key, "status": "failed", "error": None, "epochs": 0, "env_steps": 0,
              "train_seconds": 0.0, "return_moving_average": None, "return_last": None}
    if not os.path.isdir(spec.root):
        result["error"] = (f"the sweep folder {spec.root} is not visible on {socket.gethostname()}; "
                           f"put --logdir on a filesystem that every node mounts")
        return result
    os.makedirs(os.path.dirname(spec.run_dir), exist_ok=True)
    try:
        os.mkdir(spec.run_dir)
    except FileExistsError:
        result["error"] = f"run folder {spec.run_dir} exists already; it is not overwritten"
        return result
    with open(os.path.join(spec.run_dir, CONSOLE_FILE), "w", encoding="utf-8") as log:
        saved = _redirect_output(log)
        try:
            from experiments import hparams, runs

            agent = runs.build_agent(Config.from_dict(spec.config))
            outcome = runs.train_in_folder(agent, spec.run_dir, stream=sys.stdout, progress_bar=False,
                                           hparams=spec.hparams, trial_id=spec.key)
            final = hparams.final_values(outcome.rows)
            result.update(status="interrupted" if outcome.interrupted else "done", epochs=outcome.epochs,
                          env_steps=outcome.env_steps, train_seconds=outcome.train_seconds,
                          return_moving_average=final.get("final/return_moving_average"),
                          return_last=final.get("final/return_average"))
        except KeyboardInterrupt:
            result.update(status="interrupted", error="interrupted before the first epoch")
        except Exception as exc:  # one failed run must not stop the others: report it instead
            traceback.print_exc(file=sys.stdout)
            result["error"] = str(exc) if isinstance(exc, UsageError) else f"{type(exc).__name__}: {exc}"
        finally:
            sys.stdout.flush()
            _restore_output(saved)
    result["wall_seconds"] = time.monotonic() - started
    return result


def _redirect_output(log):
    """Point this process's stdout and stderr (Python's and the C++ libraries') at ``log``."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = (os.dup(1), os.dup(2), sys.stdout, sys.stderr)
    os.dup2(log.fileno(), 1)
    os.dup2(log.fileno(), 2)
    sys.stdout = sys.stderr = log
    return saved


def _restore_output(saved) -> None:
    out, err, sys.stdout, sys.stderr = saved
    os.dup2(out, 1)
    os.dup2(err, 2)
    os.close(out)
    os.close(err)


def _child_main(spec: RunSpec, connection) -> None:
    signal.signal(signal.SIGINT, _interrupt_once)
    connection.send(execute(spec))
    connection.close()


# --- progress display ----------------------------------------------------------------------------------------
def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}" if seconds >= 3600 \
        else f"{seconds // 60}:{seconds % 60:02d}"


class Progress:
    """Runs done / running / failed, elapsed and ETA: a bar on a terminal, and one line per finished run."""

    def __init__(self, total: int, stream=None):
        from tqdm import tqdm

        self.total = total
        self.stream = stream if stream is not None else sys.stdout
        self.running: set[str] = set()
        self.results: dict[str, dict] = {}
        self.start = time.monotonic()
        self._bar = tqdm(total=total, unit="run", file=sys.stderr, leave=False, dynamic_ncols=True, disable=None)

    @property
    def counts(self) -> tuple[int, int]:
        failed = sum(r["status"] == "failed" for r in self.results.values())
        return len(self.results) - failed, failed

    def status(self) -> str:
        done, failed = self.counts
        elapsed = time.monotonic() - self.start
        finished = len(self.results)
        eta = _clock(elapsed / finished * (self.total - finished)) if finished else "?"
        return (f"{done} done, {len(self.running)} running, {failed} failed of {self.total}; "
                f"elapsed {_clock(elapsed)}, ETA {eta}")

    def started(self, key: str) -> None:
        self.running.add(key)
        self._refresh()

    def finished(self, result: dict) -> None:
        if result["key"] in self.results:
            return
        self.running.discard(result["key"])
        self.results[result["key"]] = result
        self._bar.update(1)
        self._bar.clear()
        print(f"[{len(self.results)}/{self.total}] {describe(result)}  |  {self.status()}", file=self.stream,
              flush=True)
        self._refresh()

    def _refresh(self) -> None:
        done, failed = self.counts
        self._bar.set_postfix_str(f"{done} done, {len(self.running)} running, {failed} failed")

    def close(self) -> None:
        self._bar.close()


def describe(result: dict) -> str:
    if result["status"] == "failed":
        return f"failed {result['key']}: {result['error']}"
    text = f"{result['status']:<4} {result['key']}: {result['epochs']} epochs, {result['env_steps']} env steps"
    if result.get("return_moving_average") is not None:
        text += (f", last return {result['return_last']:.1f}, "
                 f"last-5 average {result['return_moving_average']:.1f}")
    return text


# --- backends ------------------------------------------------------------------------------------------------
def run_local(specs: list[RunSpec], workers: int, progress: Progress) -> bool:
    """A pool of spawned processes, one per run, at most ``workers`` at once. Returns False if interrupted."""
    import multiprocessing
    from multiprocessing.connection import wait

    context = multiprocessing.get_context("spawn")
    pending = list(reversed(specs))
    running: dict[int, tuple] = {}  # process sentinel -> (process, spec, connection)
    interrupts = 0
    while pending or running:
        try:
            while pending and len(running) < workers and not interrupts:
                spec = pending.pop()
                receiver, sender = context.Pipe(duplex=False)
                process = context.Process(target=_child_main, args=(spec, sender), name=f"run {spec.key}")
                process.start()
                sender.close()
                running[process.sentinel] = (process, spec, receiver)
                progress.started(spec.key)
            for sentinel in wait(list(running), timeout=1.0):
                process, spec, receiver = running.pop(sentinel)
                try:
                    result = receiver.recv()
                except EOFError:  # the process died without reporting (killed, out of memory...)
                    result = {"key": spec.key, "status": "failed", "epochs": 0, "env_steps": 0,
                              "error": f"the run's process ended with exit code {process.exitcode}"}
                process.join()
                receiver.close()
                progress.finished(result)
            if not interrupts:
                progress._refresh()
        except KeyboardInterrupt:
            interrupts += 1
            pending.clear()
            for process, _, _ in running.values():
                if interrupts == 1:
                    os.kill(process.pid, signal.SIGINT)  # also when only this process got the Ctrl-C
                else:
                    process.terminate()
            print(f"\ninterrupted: no new runs; {len(running)} running run(s) keep their completed epochs"
                  + (" (stopping them now)" if interrupts > 1 else "; Ctrl-C again to stop them at once"),
                  file=sys.stderr, flush=True)
    return not interrupts


def run_ray(specs: list[RunSpec], workers: int | None, address: str | None, progress: Progress) -> bool:
    """Ray Tune: one trial per run (its own worker process, no actor reuse). Returns False if interrupted."""
    import tempfile

    if not address:
        # With this set, Ray takes the loopback address as the node's IP, so a Ray started here for the sweep
        # binds its servers to 127.0.0.1 only (it must be set before Ray is imported).
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")  # the run folders are the results
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")  # the legacy reporter honours verbose=0
    try:
        import ray
        from ray import tune
    except ImportError:
        raise UsageError("--backend ray needs Ray Tune: pip install -e '.[ray]'") from None

    class Report(tune.Callback):
        def on_trial_start(self, iteration, trials, trial, **info):
            progress.started(specs[trial.config["index"]].key)

        def on_trial_result(self, iteration, trials, trial, result, **info):
            if "run_result" in result:
                progress.finished(result["run_result"])

        def on_trial_error(self, iteration, trials, trial, **info):
            spec = specs[trial.config["index"]]
            progress.finished({"key": spec.key, "status": "failed", "epochs": 0, "env_steps": 0,
                               "error": f"Ray trial failed: {trial.error_message or 'see the Ray logs'}"})

    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers or os.cpu_count(), num_gpus=0, include_dashboard=False, log_to_driver=False)
    storage = tempfile.mkdtemp(prefix="sweep-ray-")
    try:
        concurrent = workers or int(ray.cluster_resources().get("CPU", 1))
        trainable = tune.with_resources(tune.with_parameters(_ray_trial, specs=specs), {"cpu": 1})
        tuner = tune.Tuner(
            trainable, param_space={"index": tune.grid_search(list(range(len(specs))))},
            tune_config=tune.TuneConfig(max_concurrent_trials=concurrent, reuse_actors=False),
            run_config=tune.RunConfig(name=os.path.basename(specs[0].root), storage_path=storage, verbose=0,
                                      callbacks=[Report()], failure_config=tune.FailureConfig(max_failures=0)))
        tuner.fit()
    except KeyboardInterrupt:
        pass
    finally:
        if started_here:
            ray.shutdown()
        import shutil
        shutil.rmtree(storage, ignore_errors=True)
    return len(progress.results) == len(specs)


def _has_ray_tune() -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec("ray.tune") is not None
    except ImportError:  # no ray at all
        return False


def _ray_trial(config: dict, specs: list[RunSpec]) -> dict:
    return {"run_result": execute(specs[config["index"]])}


# --- the command ---------------------------------------------------------------------------------------------
def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Run a preset over many seeds and a grid of settings, locally "
                                              "or on Ray; each run gets its own run folder.")
    add_config_arguments(p, exclude=("seed",))
    p.add_argument("--seeds", default="0-4", metavar="0-9", help="seeds to run, e.g. 0-9 or 0,3,5-7 (default 0-4)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                   help="a config field and its values (repeat for more fields; every combination runs); "
                        "layer sizes as 64x64, booleans as true,false")
    p.add_argument("--name", type=folder_name, metavar="SWEEP",
                   help="sweep folder under --logdir (default: preset name, date and time); never reused")
    p.add_argument("--logdir", default="tb_logs", type=folder_path, metavar="DIR", help="log root (default: tb_logs)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local: a pool of processes on this machine (default); ray: Ray Tune trials")
    p.add_argument("--workers", type=int, metavar="N",
                   help="runs at once (default: the core count; with ray, the cluster's CPUs)")
    p.add_argument("--ray-address", metavar="ADDR", default=os.environ.get("RAY_ADDRESS"),
                   help="Ray cluster to connect to (default: $RAY_ADDRESS; if unset, a local Ray is started)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    base = config_from_args(args)
    seeds = parse_seeds(args.seeds)
    grid = parse_grid(args.grid)
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"invalid --workers {args.workers}: must be >= 1")
    if args.ray_address and args.backend != "ray":
        raise UsageError("--ray-address needs --backend ray")
    if args.backend == "ray" and not _has_ray_tune():
        raise UsageError("--backend ray needs Ray Tune: pip install -e '.[ray]'")
    name = args.name or f"{args.config}-{datetime.datetime.now().strftime('%Y%m%d-%H%M%S')}"
    root = os.path.abspath(os.path.join(args.logdir, name))
    check_run_count(seeds, grid)
    specs = expand(base, grid, seeds, root, name)  # every config validated before anything is written
    check_envs(specs)
    if os.path.exists(root):
        raise UsageError(f"sweep folder {display_path(root)} exists already; choose another --name")
    try:
        os.makedirs(root)
    except OSError as exc:
        raise UsageError(f"cannot create sweep folder {root!r}: {exc.strerror}; pass a writable --logdir") from None
    workers = args.workers or (os.cpu_count() or 1) if args.backend == "local" else args.workers
    with open(os.path.join(root, SWEEP_FILE), "w", encoding="utf-8") as f:
        json.dump({"preset": args.config, "base_config": base.replace(name=name).to_dict(), "seeds": list(seeds),
                   "grid": {key: [text for text, _ in values] for key, values in grid},
                   "variants": sorted({s.variant for s in specs}, key=[s.variant for s in specs].index),
                   "backend": args.backend, "workers": workers}, f, indent=2)
        f.write("\n")
    shown = display_path(root)
    where = f"{workers} worker process(es)" if args.backend == "local" else \
        f"Ray ({args.ray_address or 'local, started for this sweep'})"
    print(f"sweep folder: {shown}: {len(specs)} runs ({len(specs) // len(seeds)} variant(s) x {len(seeds)} "
          f"seed(s)) on {where}; each run's console is in its {CONSOLE_FILE}", flush=True)
    progress = Progress(len(specs))
    try:
        if args.backend == "local":
            complete = run_local(specs, workers, progress)
        else:
            complete = run_ray(specs, workers, args.ray_address, progress)
    finally:
        progress.close()
    return report(specs, progress, complete, shown)


def report(specs: list[RunSpec], progress: Progress, complete: bool, shown: str) -> int:
    results = progress.results
    failed = [results[s.key] for s in specs if s.key in results and results[s.key]["status"] == "failed"]
    interrupted = [s.key for s in specs if s.key in results and results[s.key]["status"] == "interrupted"]
    missing = [s.key for s in specs if s.key not in results]
    print(f"sweep finished: {progress.status().split(';')[0]}; {_clock(time.monotonic() - progress.start)} "
          f"elapsed")
    if interrupted:
        print(f"interrupted ({len(interrupted)}), completed epochs kept: {', '.join(interrupted)}")
    if missing:
        print(f"not finished ({len(missing)}; never started, or stopped by Ray): {', '.join(missing)}")
    for result in failed:
        print(f"FAILED {result['key']}: {result['error']}", file=sys.stderr)
    if len(failed) < len(results):
        from experiments.commands import shell_path

        print(f"look at it: python -m experiments.plot {shell_path(shown)}")
        print(f"            tensorboard --logdir {shell_path(shown)} --host 127.0.0.1")
    if not complete or interrupted or missing:
        return 130
    return 1 if failed else 0


if __name__ == "__main__":
    # Run the imported module's main, so the specs and functions sent to other processes are
    # experiments.sweep's (importable there), not this __main__'s.
    from experiments import sweep

    sys.exit(run_main(sweep.main, prog=PROG))
