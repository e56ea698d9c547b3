"""The Ray backend: one Ray Tune trial per run, on a cluster (``--ray-address`` or ``RAY_ADDRESS``) or on a
local Ray, bound to 127.0.0.1, that is started and stopped for the sweep. A trial trains in its own working
directory on its node and reports the run folder to Tune's storage (``--storage``) after every checkpoint;
the sweep copies it from there into the sweep folder, so no node needs to see the sweep folder."""
from __future__ import annotations

import importlib.util
import io
import ipaddress
import logging
import os
import shutil
import signal
import socket
import tarfile
import tempfile
import time

from blocs.commands import pip_install
from blocs.errors import UsageError, message_line
from experiments.runs import provenance
from experiments.runs.workers import first_session_as_a_command
from experiments.sweep_lab.backends import Backend
from experiments.sweep_lab.job import execute, unreported


class RayBackend(Backend):
    name = "ray"
    help = "Ray Tune trials, on a cluster or on a Ray started here"
    flags = ("ray_address", "storage")

    @staticmethod
    def add_arguments(parser) -> None:
        parser.add_argument("--ray-address", metavar="ADDR", default=os.environ.get("RAY_ADDRESS"),
                            help="Ray cluster to connect to: HOST:PORT of its head, or auto (default: $RAY_ADDRESS; "
                                 "if unset, a local Ray is started on 127.0.0.1)")
        parser.add_argument("--storage", metavar="PATH_OR_URI",
                            help="with ray: where trials put their run folders for the sweep to collect; a path "
                                 "every node mounts or a URI such as s3://bucket/path (default: a temporary folder "
                                 "here)")

    def __init__(self, args):
        super().__init__(args)
        if not args.ray_address or _is_loopback(args.ray_address):
            # A Ray started here binds its servers to 127.0.0.1 only: with this set before Ray is first imported,
            # Ray takes the loopback address as the node's address (it is read once, at import). A cluster at a
            # loopback address needs it too, or Ray would reach for it at this machine's external address.
            os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage report leaves the machine
        if not _has_ray_tune():
            raise UsageError(f"--backend ray needs Ray Tune: {pip_install('-e', '.[ray]')}")
        self.storage = check_storage(args.storage)
        self.started_ray = False

    def start(self, workers: int | None) -> None:
        os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")  # the run folders are the results
        os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")  # the legacy reporter honours verbose=0
        os.environ.setdefault("TUNE_PRINT_ALL_TRIAL_ERRORS", "0")  # a failed run is reported in one line
        kept = signal.getsignal(signal.SIGTERM)
        try:
            self.started_ray = connect_ray(workers, self.args.ray_address)  # a bad address stops here
        finally:  # ray.init takes SIGTERM over (a C++ stack dump, then exit code 15): the sweep's stop again
            if kept is not None:
                signal.signal(signal.SIGTERM, kept)

    def where(self, workers: int | None) -> str:
        return f"Ray ({self.args.ray_address or 'local, started for this sweep'})"

    def run(self, jobs: list, workers: int | None, progress) -> bool:
        return run_ray(jobs, workers, self.storage, progress)

    def close(self) -> None:
        if self.started_ray:
            import ray
            ray.shutdown()


def _is_loopback(address: str) -> bool:
    """``127.0.0.1:6379``, ``localhost:6379``, ``[::1]:6379``: a cluster reachable from this machine only."""
    host = address.rpartition(":")[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _checked_folder(storage: str) -> str:
    """A local ``--storage`` made absolute, once its nearest existing folder is a writable folder."""
    path = folder = os.path.abspath(storage)
    while not os.path.exists(folder):
        folder = os.path.dirname(folder)
    if not os.path.isdir(folder):
        raise UsageError(f"--storage {storage!r}: {folder!r} is a file; give a folder (made if missing) or a URI "
                         f"such as s3://bucket/path")
    if not os.access(folder, os.W_OK):
        raise UsageError(f"--storage {storage!r}: {folder!r} is not writable; give a writable folder or a URI")
    return path


def check_storage(storage: str | None) -> str | None:
    """A local path made absolute, or a URI that pyarrow's filesystems take; UsageError otherwise."""
    if storage is None:
        return None
    if "://" not in storage:
        return _checked_folder(storage)
    try:
        import pyarrow.fs
        pyarrow.fs.FileSystem.from_uri(storage)
    except ImportError:
        raise UsageError("--storage with a URI needs pyarrow (it comes with ray[tune])") from None
    except Exception as exc:  # pyarrow's errors for an unknown scheme, a bad bucket...
        raise UsageError(f"--storage {storage!r}: {message_line(exc)}; give a path or a URI such as "
                         f"s3://bucket/path") from None
    return storage


def pack_folder(path: str) -> bytes:
    """A run folder as gzipped tar bytes, to hand it to a Ray trial on any node."""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        tar.add(path, arcname=".")
    return buffer.getvalue()


def unpack_folder(data: bytes, path: str) -> None:
    os.makedirs(path)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        tar.extractall(path, filter="data")


def collect(checkpoint, run_dir: str) -> None:
    """Copy a trial's reported run folder from Ray Tune's storage into the sweep folder, replacing the copy
    there only once the new one is complete (a crash leaves the old one, or the new one, never a mix)."""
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


REUSE_ACTORS = True
"""A trial's worker process trains the next trial too (Tune's ``reuse_actors``), so each worker process
pays TensorFlow's import once, not each run. Each run still builds its own graph and session, and has the
numbers of the same run on the local backend."""
NODE_DEATH_SECONDS = 15.0
"""How long a failed trial's node is watched for being declared dead before the failure is put on its worker."""


def describe_trial_error(run_dir: str) -> str:
    """A failed Ray trial in one line. A trial never fails for a run's own errors (those are its result), so
    it was Ray's: its node was lost (the node it ran on, by its run.json, is no longer alive), or its worker."""
    import ray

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
            raise UsageError(f"--ray-address {address}: cannot connect ({message_line(exc)}); start a cluster with "
                             f"'ray start --head' or fix the address") from None
    else:
        # Every server of this Ray on the loopback interface only (with the environment variable set in
        # main() before Ray was imported, Ray takes 127.0.0.1 as this node's address), and no dashboard.
        ray.init(num_cpus=workers or os.cpu_count(), num_gpus=0, include_dashboard=False, log_to_driver=False,
                 _node_ip_address="127.0.0.1", logging_level=logging.ERROR)
    return True


def run_ray(jobs: list, workers: int | None, storage: str | None, progress) -> bool:
    """Ray Tune: one trial per run, on the Ray connected by :func:`connect_ray` (worker processes reused from
    one trial to the next: :data:`REUSE_ACTORS`). Each trial trains in its own
    trial directory on its node and reports the run folder to Tune's ``storage`` after every checkpoint; the
    sweep copies it from there into its sweep folder. Returns False if interrupted."""

    import ray

    logging.getLogger("ray.tune").setLevel(logging.CRITICAL)  # failed trials are reported here, in one line
    specs = [job.spec for job in jobs]
    made_storage = storage is None
    storage = storage or tempfile.mkdtemp(prefix="sweep-ray-")
    kept = signal.signal(signal.SIGTERM, _stop_tune(progress))
    try:
        concurrent = workers or int(ray.cluster_resources().get("CPU", 1))
        _tuner(jobs, concurrent, storage, _report_callback(specs, progress, storage)).fit()
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, kept)
        if made_storage:
            shutil.rmtree(storage, ignore_errors=True)
    for spec in specs:  # trials that Tune stopped when the sweep was interrupted
        if spec.key not in progress.results and os.path.isdir(spec.run_dir):
            provenance.close_open_session(spec.run_dir, "stopped", "the sweep was interrupted; its trial was "
                                                                    "stopped by Ray")
    return all(spec.key in progress.results for spec in specs)


def _stop_tune(progress):
    """SIGTERM's handler while Tune runs: Tune stops its trials on SIGINT only, so SIGTERM is passed on to this
    process as SIGINT (a second one stops them at once, as a second Ctrl-C does), and the sweep exits 143."""
    def handle(signum, frame):
        if progress.stopped_by is None:
            progress.stopped_by = signum
        os.kill(os.getpid(), signal.SIGINT)

    return handle


def _tuner(jobs: list, concurrent: int, storage: str, callback):
    """One trial per job (``config["index"]``), ``concurrent`` at a time, one CPU each."""
    from ray import tune

    blobs = {i: pack_folder(job.spec.run_dir) for i, job in enumerate(jobs) if job.resume}
    trainable = tune.with_resources(tune.with_parameters(_ray_trial, jobs=jobs, blobs=blobs), {"cpu": 1})
    return tune.Tuner(
        trainable, param_space={"index": tune.grid_search(list(range(len(jobs))))},
        tune_config=tune.TuneConfig(max_concurrent_trials=concurrent, reuse_actors=REUSE_ACTORS),
        run_config=tune.RunConfig(
            name=f"{os.path.basename(jobs[0].spec.root)}-{os.getpid()}-{int(time.time())}", storage_path=storage,
            verbose=0, callbacks=[callback], failure_config=tune.FailureConfig(max_failures=0),
            checkpoint_config=tune.CheckpointConfig(num_to_keep=1)))


def _report_callback(specs: list, progress, storage: str):
    """A Tune callback that tells the sweep's ``progress`` of each trial, and collects each checkpoint."""
    from ray import tune

    problems: dict[str, str] = {}

    class Report(tune.Callback):
        def on_trial_start(self, iteration, trials, trial, **info):
            progress.started(specs[trial.config["index"]].key)

        def on_checkpoint(self, iteration, trials, trial, checkpoint, **info):
            spec = specs[trial.config["index"]]
            try:
                collect(checkpoint, spec.run_dir)
            except Exception as exc:  # not visible from here: a storage that is not shared
                problems[spec.key] = (f"cannot copy the run folder from the storage {storage} "
                                      f"({type(exc).__name__}: {exc}); on a cluster, pass --storage on a filesystem "
                                      f"every node mounts, or an object store URI")

        def on_trial_result(self, iteration, trials, trial, result, **info):
            if "run_result" in result:
                run_result = dict(result["run_result"])
                if run_result["key"] in problems:
                    run_result.update(status="failed", error=problems[run_result["key"]])
                progress.finished(run_result)

        def on_trial_error(self, iteration, trials, trial, **info):
            spec = specs[trial.config["index"]]
            error = describe_trial_error(spec.run_dir)
            if os.path.isdir(spec.run_dir):
                provenance.close_open_session(spec.run_dir, "failed", error)
            progress.finished(unreported(spec.key, "failed", error, lost=True))

    return Report()


def _has_ray_tune() -> bool:
    try:
        return importlib.util.find_spec("ray.tune") is not None
    except ImportError:  # no ray at all
        return False


def _ray_trial(config: dict, jobs: list, blobs: dict) -> None:
    """One Ray Tune trial: the run trains in ``run/`` of the trial's working directory on whichever node it
    got (Tune gives each trial its own, and changes into it); only what it reports reaches the storage."""
    from ray import tune

    first_session_as_a_command()  # in a new worker process, TensorFlow's thread pool is sized as a command's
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
