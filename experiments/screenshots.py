"""Screenshots of TensorBoard for the documentation: ``python -m experiments.screenshots``.

A developer's tool, not part of the test suite: it needs a Chromium (``chromium`` or ``chromium-browser``
on the PATH, or ``--chromium PATH``). It trains ``make train``'s run (preset ``essay-cartpole``, seed 0) into
a temporary log folder, or takes ``--run RUN_DIR``, serves it with TensorBoard on 127.0.0.1 at a free port,
has headless Chromium render the Scalars and Graphs dashboards into PNGs, and stops both.

    python -m experiments.screenshots                     # writes docs/images/tensorboard-*.png
"""
from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

from blocs.errors import UsageError
from experiments.cli import ArgumentParser, display_path, run_main

PROG = "python -m experiments.screenshots"

PAGES = {
    # file name -> the dashboard's URL fragment
    "tensorboard-scalars.png": "#scalars&tagFilter=returns%2Faverage%7Closs%2Fpseudo_loss%7Cpolicy%2Fentropy%7Cepisodes%2Flength_average&_smoothingWeight=0",
    "tensorboard-graph.png": "#graphs",
}
"""What is shot: the scalars (the Time Series dashboard, TensorBoard's default) and the graph."""

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars")

STARTUP_TIMEOUT = 120.0


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Screenshots of TensorBoard's dashboards for the documentation.")
    p.add_argument("--run", metavar="RUN_DIR",
                   help="run folder to show (default: train preset essay-cartpole, seed 0, into a temporary folder)")
    p.add_argument("--out", default=os.path.join("docs", "images"), metavar="DIR",
                   help="folder for the PNGs (default: docs/images)")
    p.add_argument("--chromium", metavar="PATH", help="the Chromium executable (default: chromium on the PATH)")
    p.add_argument("--size", default="1400,900", metavar="W,H", help="window size in pixels (default: 1400,900)")
    p.add_argument("--budget", type=int, default=15000, metavar="MS",
                   help="virtual time Chromium gives each page to load and draw (default: 15000)")
    return p


def find_chromium(path: str | None) -> str:
    if path:
        if shutil.which(path) is None:
            raise UsageError(f"--chromium {path!r} is not an executable; give the path of a Chromium")
        return path
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    raise UsageError("no Chromium found on the PATH: install one (on Debian: apt-get install chromium) "
                     "or give --chromium PATH")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def train_run(logdir: str) -> str:
    """``make train``'s run into ``logdir``; returns its folder."""
    cmd = [sys.executable, "-m", "experiments.train", "--config", "essay-cartpole", "--seed", "0",
           "--logdir", logdir, "--run-name", "seed0"]
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"{PROG}: training failed:\n{result.stderr[-2000:]}")
    return os.path.join(logdir, "essay-cartpole", "seed0")


def serve(logdir: str, port: int) -> subprocess.Popen:
    """TensorBoard on 127.0.0.1:``port``, returned once it answers and has loaded the run."""
    # Started in the log folder's parent with a relative --logdir: the page shows "tb_logs", no temporary path.
    parent, name = os.path.split(os.path.abspath(logdir))
    proc = subprocess.Popen([sys.executable, "-m", "tensorboard.main", "--logdir", name, "--host", "127.0.0.1",
                             "--port", str(port), "--reload_interval", "1"], cwd=parent,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + STARTUP_TIMEOUT
    while True:
        if proc.poll() is not None:
            raise SystemExit(f"{PROG}: TensorBoard exited with code {proc.returncode}")
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/data/runs", timeout=5) as response:
                if response.read().strip() not in (b"", b"[]"):
                    return proc
        except (urllib.error.URLError, ConnectionError):
            pass
        if time.monotonic() > deadline:
            stop(proc)
            raise SystemExit(f"{PROG}: TensorBoard did not serve the run within {STARTUP_TIMEOUT:.0f} s")
        time.sleep(0.5)


def stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def shoot(chromium: str, url: str, out: str, size: str, budget_ms: int) -> None:
    """One page into ``out`` (PNG), with a fresh browser profile that is removed afterwards."""
    with tempfile.TemporaryDirectory(prefix="chromium-profile-") as profile:
        cmd = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={size}",
               f"--virtual-time-budget={budget_ms}", f"--screenshot={out}", url]
        result = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    if result.returncode != 0 or not os.path.isfile(out):
        raise SystemExit(f"{PROG}: Chromium failed on {url} (exit {result.returncode}):\n{result.stderr[-2000:]}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    chromium = find_chromium(args.chromium)
    if args.run is not None and not os.path.isdir(args.run):
        raise UsageError(f"--run {args.run!r} is not a folder; give a run folder such as tb_logs/essay-cartpole/<run>")
    os.makedirs(args.out, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="screenshots-") as tmp:
        if args.run is None:
            logdir = os.path.join(tmp, "tb_logs")
            run = train_run(logdir)
        else:
            run = args.run
            logdir = os.path.join(tmp, "tb_logs")
            # Serve only this run, under its experiment's name, as `make train`'s command would show it.
            experiment = os.path.basename(os.path.dirname(os.path.abspath(run))) or "run"
            shutil.copytree(run, os.path.join(logdir, experiment, os.path.basename(os.path.abspath(run))),
                            ignore=shutil.ignore_patterns("checkpoints", "*.gif", "*.mp4"))
        port = free_port()
        proc = serve(logdir, port)
        try:
            for name, fragment in PAGES.items():
                out = os.path.join(args.out, name)
                shoot(chromium, f"http://127.0.0.1:{port}/{fragment}", out, args.size, args.budget)
                print(f"wrote {display_path(out)}")
        finally:
            stop(proc)
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main, prog=PROG))
