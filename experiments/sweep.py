"""Many seeds, many settings: ``python -m experiments.sweep --config essay-cartpole --seeds 0-9``.

The preset (with any config flag applied to every run), times the ``--grid`` values, times the seeds, gives
the runs. Each is a normal training run in its own process, with its own run folder
``<logdir>/<sweep>/<variant>/seed-<s>/``, so TensorBoard and ``experiments.plot`` compare them directly.
``--backend local`` (default) runs them on a pool of spawned processes on this machine; ``--backend ray``
hands them to Ray Tune, one trial each, on a cluster (``--ray-address`` or ``RAY_ADDRESS``) or on a local
Ray, bound to 127.0.0.1, that is started and stopped for the sweep. A Ray trial trains in its own working
directory on its node and reports the run folder to Tune's storage (``--storage``) after every checkpoint;
the sweep copies it from there into the sweep folder, so no node needs to see the sweep folder.
``--resume SWEEP_DIR`` continues an interrupted sweep: finished runs are kept, stopped ones continue from
their last checkpoint, missing ones start.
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

from blocs.commands import pip_install
from blocs.config import SEED_LIMIT, Config
from blocs.criterion import WINDOW
from blocs.errors import UsageError
from experiments.cli import ArgumentParser, add_config_arguments, config_from_args, display_path, folder_name, \
    folder_path, run_main

PROG = "python -m experiments.sweep"
SWEEP_FILE = "sweep.json"
CONSOLE_FILE = "console.log"
"""Each run's console table and any error, in its run folder (runs of a sweep do not print to the terminal)."""
NO_GRID_VARIANT = "base"
"""Variant folder name of a sweep without ``--grid``."""
NOT_IN_GRID = ("name", "seed")
"""Set by ``--name`` and ``--seeds`` instead."""
LIST_VALUES = ";"
"""Separates the values of a list field in ``--grid`` (its elements are separated by commas, as on its flag)."""
MAX_RUNS = 10_000
"""The most runs one sweep may have (seeds x grid combinations); more is refused before anything is built."""


# --- what to run ---------------------------------------------------------------------------------------------
def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0-4,7"`` -> ``(0, 1, 2, 3, 4, 7)``; each seed once, in the given order; at most :data:`MAX_RUNS`
    seeds (counted before any list is built)."""
    ranges = []
    try:
        for part in (p.strip() for p in text.split(",")):
            if not part:
                continue
            first, dash, last = part.partition("-")
            low, high = int(first), int(last) if dash else int(first)
            if low < 0 or high < low or high >= SEED_LIMIT:
                raise ValueError
            ranges.append((low, high))
    except ValueError:
        raise UsageError(f"--seeds {text!r}: expected seeds >= 0 and < 2**63 such as 0-9 or 0,3,5-7") from None
    if not ranges:
        raise UsageError("--seeds is empty; give seeds such as 0-9")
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


def grid_keys() -> dict[str, str]:
    """Every spelling ``--grid`` accepts -> the config field: the field's name and its flags' spellings (those
    that take a value or set the field True)."""
    from blocs.config import field_names
    from experiments.cli import flag_spellings

    keys = {}
    for name in field_names():
        keys[name] = name
        for flag in flag_spellings(name)[0]:
            keys[flag[2:]] = name
    return keys


def grid_texts(name: str, values: str) -> list[tuple[str, str]]:
    """(folder text, flag text) of each value of a ``--grid`` item: values are separated by commas, or, for a
    list field, by ``;`` (a value ``64,64`` is the list, as ``--hidden 64,64``). The older spelling of layer
    sizes, ``64x64`` with commas between values (``32,64x64``), still reads as it did."""
    if _is_list(name):
        if LIST_VALUES not in values and "x" in values:  # the older spelling
            return [(text, text.replace("x", ",")) for text in (v.strip() for v in values.split(",")) if text]
        return [(text, text) for text in (v.strip() for v in values.split(LIST_VALUES)) if text]
    return [(text, text) for text in (v.strip() for v in values.split(",")) if text]


def _is_list(name: str) -> bool:
    from experiments.cli import config_field

    return config_field(name).type.startswith("tuple")


def parse_grid(items: list[str]) -> list[tuple[str, list[tuple[str, object]]]]:
    """``["lr=0.01,0.02"]`` -> ``[("lr", [("0.01", 0.01), ("0.02", 0.02)])]``: field, then (text, value) pairs.

    Each value is read by the parser of the field's flag (:func:`experiments.cli.parse_field_value`); the
    values of a list field are separated by ``;`` (``hidden_sizes=32;64,64``).
    """
    import argparse

    from experiments.cli import parse_field_value

    keys = grid_keys()
    grid: list[tuple[str, list[tuple[str, object]]]] = []
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip().lstrip("-")
        name = keys.get(key, keys.get(key.replace("-", "_"), key))
        if not sep or not key:
            raise UsageError(f"--grid {item!r}: expected key=value1,value2 such as lr=0.01,0.02")
        if name in NOT_IN_GRID:
            raise UsageError(f"--grid {item!r}: {name} cannot be swept"
                             + ("; give the seeds with --seeds" if name == "seed" else ""))
        if name not in keys.values():
            known = ", ".join(sorted(set(keys.values()) - set(NOT_IN_GRID)))
            raise UsageError(f"--grid {item!r}: unknown config field {key!r}; known: {known}")
        if name in (g[0] for g in grid):
            raise UsageError(f"--grid {item!r}: {name} is given twice; list all its values in one --grid")
        parsed = []
        for text, flag_text in grid_texts(name, values):
            if "/" in text or "\\" in text:
                raise UsageError(f"--grid {item!r}: values become folder names and cannot contain '/'")
            try:
                parsed.append((text, parse_field_value(name, flag_text)))
            except argparse.ArgumentTypeError as exc:
                hint = f"; separate the values of a list by ';', its elements by ',' ({name}='32;64,64')" \
                    if _is_list(name) else ""
                raise UsageError(f"--grid {item!r}: bad value {text!r} for {name} ({exc}){hint}") from None
        if not parsed:
            raise UsageError(f"--grid {item!r}: no values; give them as {key}=value1,value2")
        grid.append((name, parsed))
    return grid


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a sweep; plain data, so it crosses process (and machine) boundaries."""

    root: str
    """Absolute path of the sweep folder (on the machine that runs the sweep)."""
    variant: str
    seed: int
    config: dict
    hparams: dict
    command: str = ""
    """The sweep's command line, recorded in the run's ``run.json``."""

    @property
    def key(self) -> str:
        return f"{self.variant}/seed-{self.seed}"

    @property
    def run_dir(self) -> str:
        return os.path.join(self.root, self.variant, f"seed-{self.seed}")


def expand(base: Config, grid, seeds, root: str, name: str, command: str = "") -> list[RunSpec]:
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
                                 hparams={"variant": variant, **hparams}, command=command))
    return specs


# --- where a sweep stands ------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class RunState:
    """A run folder of the sweep folder as ``--resume`` finds it."""

    kind: str
    """``finished`` (kept), ``partial`` (continues from its last checkpoint) or ``missing`` (starts)."""
    epochs_done: int = 0
    env_steps: int = 0


def run_state(spec: RunSpec) -> RunState:
    """Finished, partial or missing; a folder without any checkpoint counts as missing (nothing to keep)."""
    from agents.checkpoints import Checkpoints

    checkpoints = os.path.join(spec.run_dir, "checkpoints")
    if not os.path.isdir(spec.run_dir) or not os.path.exists(os.path.join(checkpoints, "last.json")):
        return RunState("missing")
    last = Checkpoints(checkpoints).latest("last")
    epochs = spec.config["epochs"]
    kind = "finished" if last.epochs_done >= epochs else "partial"
    return RunState(kind, last.epochs_done, last.env_steps)


# --- one run, in its own process -----------------------------------------------------------------------------
def _interrupt_once(signum, frame):
    """The first Ctrl-C stops the run (its completed epochs are kept); later ones are ignored while it saves."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


def _reporting_checkpoints(run_dir: str, config: Config, on_saved):
    """The run folder's checkpoints, calling ``on_saved(epochs_done)`` after each ``last`` checkpoint is on disk."""
    from agents.checkpoints import Checkpoints

    class Reporting(Checkpoints):
        def save_last(self, agent):
            info = super().save_last(agent)
            on_saved(info.epochs_done)
            return info

    return Reporting(os.path.join(run_dir, "checkpoints"), config.checkpoint_every, config.keep_checkpoints)


def execute(spec: RunSpec, run_dir: str | None = None, resume: bool = False, on_saved=None) -> dict:
    """Train one run into ``run_dir`` (default: its folder in the sweep folder), or continue it there from
    its last checkpoint (``resume``); never raises: the result says done, interrupted or failed (and why).

    ``on_saved(epochs_done)`` is called after every ``last`` checkpoint (a Ray trial reports it to Tune).
    """
    from experiments import provenance

    started = time.monotonic()
    run_dir = run_dir or spec.run_dir
    result = {"key": spec.key, "status": "failed", "error": None, "epochs": 0, "env_steps": 0,
              "train_seconds": 0.0, "return_moving_average": None, "return_last": None,
              "host": socket.gethostname(), "ray_node_id": provenance.ray_node_id()}
    if not resume:
        os.makedirs(os.path.dirname(run_dir), exist_ok=True)
        try:
            os.mkdir(run_dir)
        except FileExistsError:
            result["error"] = f"run folder {run_dir} exists already; it is not overwritten"
            return result
    elif not os.path.isdir(run_dir):
        result["error"] = f"run folder {run_dir} to continue is missing"
        return result
    with open(os.path.join(run_dir, CONSOLE_FILE), "a" if resume else "w", encoding="utf-8") as log:
        saved = _redirect_output(log)
        lock = None
        try:
            from experiments import hparams, runs

            config = Config.from_dict(spec.config)
            trainer = runs.build_trainer(config)
            checkpoints = _reporting_checkpoints(run_dir, config, on_saved or (lambda epochs: None))
            if resume:  # the checks of experiments.train --resume, then the same restore
                from agents.checkpoints import check_config

                try:
                    lock = runs.RunLock(run_dir)
                    last = checkpoints.latest("last")
                    check_config(last, spec.config, os.path.join(run_dir, runs.CONFIG_FILE))
                    runs.check_writable(run_dir)
                    runs.check_progress(run_dir, last.epochs_done, last.env_steps, runs.progress_columns(trainer))
                    info = checkpoints.resume(trainer)
                    runs.keep_progress_rows(run_dir, info.epochs_done)
                    checkpoints.remove_stale()
                except BaseException:
                    trainer.close()
                    raise
                print(f"continued after epoch {info.epochs_done - 1}", flush=True)
            outcome = runs.train_in_folder(trainer, run_dir, stream=sys.stdout, progress_bar=False,
                                           hparams=spec.hparams, trial_id=spec.key, checkpoints=checkpoints,
                                           resumed=resume, command=spec.command or None,
                                           provenance_extra={"sweep_run": spec.key, "setup_seconds": round(
                                               time.monotonic() - started, 3)})
            final = hparams.final_values(runs.progress_numbers(run_dir) if resume else outcome.rows)
            result.update(status="interrupted" if outcome.interrupted else "done", epochs=outcome.epochs,
                          env_steps=outcome.env_steps, train_seconds=outcome.train_seconds,
                          return_moving_average=final.get("final/return_moving_average"),
                          return_last=final.get("final/return_average"))
        except KeyboardInterrupt:
            result.update(status="interrupted", error="interrupted before the first epoch")
        except Exception as exc:  # one failed run must not stop the others: report it instead
            traceback.print_exc(file=sys.stdout)
            result["error"] = str(exc) if isinstance(exc, UsageError) else f"{type(exc).__name__}: {exc}"
            if not provenance.read(run_dir):  # it failed before training began: say so in run.json too
                provenance.Session(run_dir, spec.command or None, sweep_run=spec.key).end(
                    "failed", provenance.one_line(exc))
        finally:
            if lock is not None:
                lock.release()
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


def _child_main(spec: RunSpec, resume: bool, connection) -> None:
    signal.signal(signal.SIGINT, _interrupt_once)
    connection.send(execute(spec, resume=resume))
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

    def kept(self, result: dict) -> None:
        """A run finished by an earlier session of the sweep (``--resume``): counted, not printed."""
        self.results[result["key"]] = result
        self._bar.update(1)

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
                 f"last-{WINDOW} average {result['return_moving_average']:.1f}")
    if result.get("host"):
        from experiments.provenance import where
        text += f", on {where(result)}"
    return text


# --- backends ------------------------------------------------------------------------------------------------
Job = tuple  # (RunSpec, resume: bool)


def run_local(jobs: list[Job], workers: int, progress: Progress) -> bool:
    """A pool of spawned processes, one per run, at most ``workers`` at once. Returns False if interrupted."""
    import multiprocessing
    from multiprocessing.connection import wait

    context = multiprocessing.get_context("spawn")
    pending = list(reversed(jobs))
    running: dict[int, tuple] = {}  # process sentinel -> (process, spec, connection)
    interrupts = 0
    while pending or running:
        try:
            while pending and len(running) < workers and not interrupts:
                spec, resume = pending.pop()
                receiver, sender = context.Pipe(duplex=False)
                process = context.Process(target=_child_main, args=(spec, resume, sender), name=f"run {spec.key}")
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


def pack_folder(path: str) -> bytes:
    """A run folder as gzipped tar bytes, to hand it to a Ray trial on any node."""
    import io
    import tarfile

    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        tar.add(path, arcname=".")
    return buffer.getvalue()


def unpack_folder(data: bytes, path: str) -> None:
    import io
    import tarfile

    os.makedirs(path)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        tar.extractall(path, filter="data")


def collect(checkpoint, run_dir: str) -> None:
    """Copy a trial's reported run folder from Ray Tune's storage into the sweep folder, replacing the copy
    there only once the new one is complete (a crash leaves the old one, or the new one, never a mix)."""
    import shutil

    parent, name = os.path.split(run_dir)
    os.makedirs(parent, exist_ok=True)
    incoming, old = os.path.join(parent, f".{name}.incoming"), os.path.join(parent, f".{name}.old")
    shutil.rmtree(incoming, ignore_errors=True)
    checkpoint.to_directory(incoming)
    shutil.rmtree(old, ignore_errors=True)
    if os.path.exists(run_dir):
        os.rename(run_dir, old)
    os.rename(incoming, run_dir)
    shutil.rmtree(old, ignore_errors=True)


NODE_DEATH_SECONDS = 15.0
"""How long a failed trial's node is watched for being declared dead before the failure is put on its worker."""


def describe_trial_error(run_dir: str) -> str:
    """A failed Ray trial in one line. A trial never fails for a run's own errors (those are its result), so
    it was Ray's: its node was lost (the node it ran on, by its run.json, is no longer alive), or its worker."""
    import ray

    from experiments import provenance

    node = (provenance.last_session(run_dir) or {}).get("ray_node_id") if os.path.isdir(run_dir) else None
    deadline = time.monotonic() + NODE_DEATH_SECONDS
    while node:  # the cluster may take a moment to notice that a node is gone
        if not {n.get("NodeID"): n.get("Alive") for n in ray.nodes()}.get(node, False):
            return f"lost with its Ray node {node[:8]}; --resume continues it from its last collected checkpoint"
        if time.monotonic() > deadline:
            break
        time.sleep(0.5)
    return "its Ray worker process died (see the Ray logs); --resume continues it from its last collected checkpoint"


def connect_ray(workers: int | None, address: str | None):
    """Connect to the cluster at ``address``, or start a local Ray on 127.0.0.1; UsageError if it fails."""
    import logging

    try:
        import ray
    except ImportError:
        raise UsageError(f"--backend ray needs Ray Tune: {pip_install('-e', '.[ray]')}") from None
    if ray.is_initialized():
        return False
    if address:
        if address != "auto" and "://" not in address:
            host, _, port = address.rpartition(":")
            if not host or not port.isdigit():
                raise UsageError(f"--ray-address {address!r}: expected HOST:PORT of the cluster's head (such as "
                                 f"10.0.0.5:6379) or auto")
            try:
                socket.create_connection((host, int(port)), timeout=5).close()
            except OSError as exc:
                raise UsageError(f"--ray-address {address}: no Ray cluster answers there "
                                 f"({exc.strerror or exc}); start one with 'ray start --head' or fix the address") \
                    from None
        try:
            ray.init(address=address, log_to_driver=False, logging_level=logging.ERROR)
        except Exception as exc:  # Ray's ConnectionError and its relatives
            line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise UsageError(f"--ray-address {address}: cannot connect ({line}); start a cluster with "
                             f"'ray start --head' or fix the address") from None
    else:
        # Every server of this Ray on the loopback interface only (with the environment variable set in
        # main() before Ray was imported, Ray takes 127.0.0.1 as this node's address), and no dashboard.
        ray.init(num_cpus=workers or os.cpu_count(), num_gpus=0, include_dashboard=False, log_to_driver=False,
                 _node_ip_address="127.0.0.1", logging_level=logging.ERROR)
    return True


def run_ray(jobs: list[Job], workers: int | None, storage: str | None, progress: Progress) -> bool:
    """Ray Tune: one trial per run (its own worker process, no actor reuse), on the Ray connected by
    :func:`connect_ray`. Each trial trains in its own trial directory on its node and reports the run folder
    to Tune's ``storage`` after every checkpoint; the sweep copies it from there into its sweep folder.
    Returns False if interrupted."""
    import shutil
    import tempfile

    import logging

    import ray
    from ray import tune

    logging.getLogger("ray.tune").setLevel(logging.CRITICAL)  # failed trials are reported here, in one line
    specs = [spec for spec, _ in jobs]
    blobs = {i: pack_folder(spec.run_dir) for i, (spec, resume) in enumerate(jobs) if resume}
    problems: dict[str, str] = {}

    class Report(tune.Callback):
        def on_trial_start(self, iteration, trials, trial, **info):
            progress.started(specs[trial.config["index"]].key)

        def on_checkpoint(self, iteration, trials, trial, checkpoint, **info):
            spec = specs[trial.config["index"]]
            try:
                collect(checkpoint, spec.run_dir)
            except Exception as exc:  # not visible from here: a storage that is not shared
                problems[spec.key] = (f"cannot copy the run folder from the storage {storage_shown} "
                                      f"({type(exc).__name__}: {exc}); on a cluster, pass --storage on a filesystem "
                                      f"every node mounts, or an object store URI")

        def on_trial_result(self, iteration, trials, trial, result, **info):
            if "run_result" in result:
                run_result = dict(result["run_result"])
                if run_result["key"] in problems:
                    run_result.update(status="failed", error=problems[run_result["key"]])
                progress.finished(run_result)

        def on_trial_error(self, iteration, trials, trial, **info):
            from experiments import provenance

            spec = specs[trial.config["index"]]
            error = describe_trial_error(spec.run_dir)
            if os.path.isdir(spec.run_dir):
                provenance.close_open_session(spec.run_dir, "failed", error)
            progress.finished({"key": spec.key, "status": "failed", "epochs": 0, "env_steps": 0,
                               "lost": True, "error": error})

    made_storage = storage is None
    storage = storage or tempfile.mkdtemp(prefix="sweep-ray-")
    storage_shown = storage
    try:
        concurrent = workers or int(ray.cluster_resources().get("CPU", 1))
        trainable = tune.with_resources(tune.with_parameters(_ray_trial, jobs=jobs, blobs=blobs), {"cpu": 1})
        tuner = tune.Tuner(
            trainable, param_space={"index": tune.grid_search(list(range(len(jobs))))},
            tune_config=tune.TuneConfig(max_concurrent_trials=concurrent, reuse_actors=False),
            run_config=tune.RunConfig(
                name=f"{os.path.basename(specs[0].root)}-{os.getpid()}-{int(time.time())}", storage_path=storage,
                verbose=0, callbacks=[Report()], failure_config=tune.FailureConfig(max_failures=0),
                checkpoint_config=tune.CheckpointConfig(num_to_keep=1)))
        tuner.fit()
    except KeyboardInterrupt:
        pass
    finally:
        if made_storage:
            shutil.rmtree(storage, ignore_errors=True)
    from experiments import provenance

    for spec in specs:  # trials that Tune stopped when the sweep was interrupted
        if spec.key not in progress.results and os.path.isdir(spec.run_dir):
            provenance.close_open_session(spec.run_dir, "stopped", "the sweep was interrupted; its trial was "
                                                                    "stopped by Ray")
    return all(spec.key in progress.results for spec in specs)


def _has_ray_tune() -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec("ray.tune") is not None
    except ImportError:  # no ray at all
        return False


def _ray_trial(config: dict, jobs: list[Job], blobs: dict) -> None:
    """One Ray Tune trial: the run trains in ``run/`` of the trial's working directory on whichever node it
    got (Tune gives each trial its own, and changes into it); only what it reports reaches the storage."""
    from ray import tune

    index = config["index"]
    spec, resume = jobs[index]
    run_dir = os.path.join(os.getcwd(), "run")
    if os.path.exists(run_dir):  # a trial started again on the same node: start from what was handed over
        import shutil
        shutil.rmtree(run_dir)
    if resume:
        unpack_folder(blobs[index], run_dir)

    def report(epochs_done: int) -> None:
        tune.report({"epochs_done": epochs_done}, checkpoint=tune.Checkpoint.from_directory(run_dir))

    result = execute(spec, run_dir=run_dir, resume=resume, on_saved=report)
    # The last report carries the whole folder, closed (events flushed, console complete, run.json ended).
    if os.path.isdir(run_dir):
        tune.report({"run_result": result}, checkpoint=tune.Checkpoint.from_directory(run_dir))
    else:
        tune.report({"run_result": result})


# --- the command ---------------------------------------------------------------------------------------------
RESUME_FLAGS = ("backend", "workers", "ray_address", "storage")
"""The flags ``--resume`` takes (where and how to run); everything else comes from the sweep's sweep.json."""


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Run a preset over many seeds and a grid of settings, locally "
                                              "or on Ray; each run gets its own run folder.")
    add_config_arguments(p, exclude=NOT_IN_GRID)
    p.add_argument("--seeds", default="0-4", metavar="0-9", help="seeds to run, e.g. 0-9 or 0,3,5-7 (default 0-4)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                   help="a config field and its values (repeat for more fields; every combination runs); "
                        "values as their flags read them; a list field's values separated by ';' "
                        "(hidden_sizes='32;64,64'), booleans as true,false")
    p.add_argument("--name", type=folder_name, metavar="SWEEP",
                   help="sweep folder under --logdir (default: preset name, date and time); never reused")
    p.add_argument("--logdir", default="tb_logs", type=folder_path, metavar="DIR", help="log root (default: tb_logs)")
    p.add_argument("--backend", choices=("local", "ray"), default=None,
                   help="local: a pool of processes on this machine (default); ray: Ray Tune trials")
    p.add_argument("--workers", type=int, metavar="N",
                   help="runs at once (default: the core count; with ray, the cluster's CPUs)")
    p.add_argument("--ray-address", metavar="ADDR", default=os.environ.get("RAY_ADDRESS"),
                   help="Ray cluster to connect to: HOST:PORT of its head, or auto (default: $RAY_ADDRESS; if "
                        "unset, a local Ray is started on 127.0.0.1)")
    p.add_argument("--storage", metavar="PATH_OR_URI",
                   help="with ray: where trials put their run folders for the sweep to collect; a path every "
                        "node mounts or a URI such as s3://bucket/path (default: a temporary folder here)")
    p.add_argument("--resume", metavar="SWEEP_DIR",
                   help="continue an interrupted sweep: finished runs are kept, stopped ones continue from "
                        "their last checkpoint, missing ones start; only --backend, --workers, --ray-address "
                        "and --storage may be given with it")
    return p


def resume_command(shown: str) -> str:
    from blocs.commands import python_module

    return python_module("experiments.sweep", "--resume", shown)


def _is_loopback(address: str) -> bool:
    """``127.0.0.1:6379``, ``localhost:6379``, ``[::1]:6379``: a cluster reachable from this machine only."""
    import ipaddress

    host = address.rpartition(":")[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_storage(storage: str | None) -> str | None:
    """A local path made absolute, or a URI that pyarrow's filesystems take; UsageError otherwise."""
    if storage is None:
        return None
    if "://" not in storage:
        return os.path.abspath(storage)
    try:
        import pyarrow.fs
        pyarrow.fs.FileSystem.from_uri(storage)
    except ImportError:
        raise UsageError("--storage with a URI needs pyarrow (it comes with ray[tune])") from None
    except Exception as exc:  # pyarrow's errors for an unknown scheme, a bad bucket...
        line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"--storage {storage!r}: {line}; give a path or a URI such as s3://bucket/path") from None
    return storage


def read_sweep(root: str) -> dict:
    path = os.path.join(root, SWEEP_FILE)
    if not os.path.isfile(path):
        raise UsageError(f"{display_path(root)!r} has no {SWEEP_FILE}; pass a sweep folder such as tb_logs/<sweep>")
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
        data["base_config"], data["seeds"], data["grid"]  # noqa: B018 - the keys resume needs
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"cannot read {path!r} ({type(exc).__name__}: {exc})") from None
    return data


def recorded_grid(texts: dict) -> list:
    """The grid of a sweep.json (field -> the value texts as given), read again one value at a time."""
    grid = []
    for key, values in texts.items():
        parsed = [parse_grid([f"{key}={text}"])[0] for text in values]
        grid.append((parsed[0][0], [pair for _, pairs in parsed for pair in pairs]))
    return grid


def check_resume_flags(parser: ArgumentParser, args) -> None:
    given = parser.given_flags(args, allowed=("resume", *RESUME_FLAGS))
    if given:
        raise UsageError(f"--resume continues a sweep with its own sweep.json; only --backend, --workers, "
                         f"--ray-address and --storage may be given with it, not {', '.join(given)}")


def plan(specs: list[RunSpec]) -> tuple[list[Job], dict[str, RunState]]:
    """What ``--resume`` does with each run: the jobs to run (continue or start) and the finished ones."""
    import shutil

    jobs, kept = [], {}
    for spec in specs:
        state = run_state(spec)
        if state.kind == "finished":
            kept[spec.key] = state
        else:
            if state.kind == "missing" and os.path.isdir(spec.run_dir):
                shutil.rmtree(spec.run_dir)  # no completed epoch was saved: nothing to keep, start again
            jobs.append((spec, state.kind == "partial"))
    return jobs, kept


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"invalid --workers {args.workers}: must be >= 1")
    if args.resume is not None:
        check_resume_flags(parser, args)
        root = os.path.abspath(args.resume.rstrip("/") or args.resume)
        recorded = read_sweep(root)
        backend = args.backend or recorded.get("backend", "local")
        name = os.path.basename(root)
        grid = recorded_grid(recorded["grid"])
        seeds = tuple(recorded["seeds"])
        base = Config.from_dict(recorded["base_config"])
        command = recorded.get("command", "")
    else:
        backend = args.backend or "local"
        base = config_from_args(args)
        seeds = parse_seeds(args.seeds)
        grid = parse_grid(args.grid)
        name = args.name or f"{args.config}-{datetime.datetime.now().strftime('%Y%m%d-%H%M%S')}"
        root = os.path.abspath(os.path.join(args.logdir, name))
        from experiments.provenance import command_line
        command = command_line() if argv is None else " ".join(["python -m experiments.sweep", *argv])
    if (args.ray_address or args.storage) and backend != "ray":
        raise UsageError(f"{'--ray-address' if args.ray_address else '--storage'} needs --backend ray")
    if backend == "ray" and (not args.ray_address or _is_loopback(args.ray_address)):
        # A Ray started here binds its servers to 127.0.0.1 only: with this set before Ray is first imported,
        # Ray takes the loopback address as the node's address (it is read once, at import). A cluster at a
        # loopback address needs it too, or Ray would reach for it at this machine's external address.
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    if backend == "ray":
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage report leaves the machine
    if backend == "ray" and not _has_ray_tune():
        raise UsageError(f"--backend ray needs Ray Tune: {pip_install('-e', '.[ray]')}")
    storage = check_storage(args.storage)
    check_run_count(seeds, grid)
    specs = expand(base, grid, seeds, root, name, command)  # every config validated before anything is written
    check_envs(specs)
    if args.resume is None and os.path.exists(root):
        raise UsageError(f"sweep folder {display_path(root)} exists already; choose another --name")
    workers = args.workers or (os.cpu_count() or 1) if backend == "local" else args.workers
    if backend == "ray":
        os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")  # the run folders are the results
        os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")  # the legacy reporter honours verbose=0
        os.environ.setdefault("TUNE_PRINT_ALL_TRIAL_ERRORS", "0")  # a failed run is reported in one line
        started_ray = connect_ray(workers, args.ray_address)  # a bad address stops here, before any write
    else:
        started_ray = False
    try:
        return sweep(args, backend, specs, root, seeds, grid, workers, storage, command)
    finally:
        if started_ray:
            import ray
            ray.shutdown()


def sweep(args, backend, specs, root, seeds, grid, workers, storage, command) -> int:
    shown = display_path(root)
    if args.resume is None:
        try:
            os.makedirs(root)
        except OSError as exc:
            raise UsageError(f"cannot create sweep folder {root!r}: {exc.strerror}; pass a writable --logdir") \
                from None
        base = Config.from_dict(specs[0].config)
        with open(os.path.join(root, SWEEP_FILE), "w", encoding="utf-8") as f:
            json.dump({"preset": args.config, "base_config": config_from_args(args).replace(name=base.name).to_dict(),
                       "seeds": list(seeds), "grid": {key: [text for text, _ in values] for key, values in grid},
                       "variants": sorted({s.variant for s in specs}, key=[s.variant for s in specs].index),
                       "backend": backend, "workers": workers, "command": command}, f, indent=2)
            f.write("\n")
        jobs, kept = [(spec, False) for spec in specs], {}
    else:
        jobs, kept = plan(specs)
    where = f"{workers} worker process(es)" if backend == "local" else \
        f"Ray ({args.ray_address or 'local, started for this sweep'})"
    if args.resume is None:
        print(f"sweep folder: {shown}: {len(specs)} runs ({len(specs) // len(seeds)} variant(s) x {len(seeds)} "
              f"seed(s)) on {where}; each run's console is in its {CONSOLE_FILE}", flush=True)
    else:
        continuing = sum(resume for _, resume in jobs)
        print(f"sweep folder: {shown} resumed: {len(kept)} finished run(s) kept, {continuing} continue from their "
              f"last checkpoint, {len(jobs) - continuing} start; on {where}", flush=True)
    progress = Progress(len(specs))
    for key, state in kept.items():
        progress.kept({"key": key, "status": "done", "epochs": state.epochs_done, "env_steps": state.env_steps,
                       "error": None})
    try:
        if not jobs:
            complete = True
        elif backend == "local":
            complete = run_local(jobs, workers, progress)
        else:
            complete = run_ray(jobs, workers, storage, progress)
    finally:
        progress.close()
    return report(specs, progress, complete, shown)


def report(specs: list[RunSpec], progress: Progress, complete: bool, shown: str) -> int:
    results = progress.results
    failed = [results[s.key] for s in specs if s.key in results and results[s.key]["status"] == "failed"]
    interrupted = [s.key for s in specs if s.key in results and results[s.key]["status"] == "interrupted"]
    stopped = [s.key for s in specs if s.key not in results and s.key in progress.running]
    missing = [s.key for s in specs if s.key not in results and s.key not in progress.running]
    print(f"sweep finished: {progress.status().split(';')[0]}; {_clock(time.monotonic() - progress.start)} "
          f"elapsed")
    if interrupted or stopped:
        print(f"interrupted ({len(interrupted) + len(stopped)}), completed epochs kept: "
              f"{', '.join(interrupted + stopped)}")
    if missing:
        print(f"not started ({len(missing)}): {', '.join(missing)}")
    for result in failed:
        print(f"FAILED {result['key']}: {result['error']}", file=sys.stderr)
    from blocs.commands import path_argument, python_module

    if len(failed) < len(results):
        from experiments.train import tensorboard_command

        print(f"look at it: {python_module('experiments.plot', path_argument(shown))}")
        print(f"            {tensorboard_command(shown)}")
    if not complete or interrupted or stopped or missing:
        print(f"stopped: {len(results) - len(failed)} of {len(specs)} runs finished; resume with: "
              f"{resume_command(path_argument(shown))}", file=sys.stderr)
        return 130
    if any(result.get("lost") for result in failed):
        print(f"runs lost with their node or worker continue with: {resume_command(path_argument(shown))}",
              file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    # Run the imported module's main, so the specs and functions sent to other processes are
    # experiments.sweep's (importable there), not this __main__'s.
    from experiments import sweep

    sys.exit(run_main(sweep.main, prog=PROG))
