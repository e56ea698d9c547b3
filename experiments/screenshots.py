"""Screenshots of TensorBoard for the documentation: ``python -m experiments.screenshots``.

A developer's tool, not part of the test suite: it needs a Chromium (``chromium`` or ``chromium-browser``
on the PATH, or ``--chromium PATH``). It trains ``make train``'s run (preset ``essay-cartpole``, seed 0) into
a temporary log folder, or takes ``--run RUN_DIR``, serves it with TensorBoard on 127.0.0.1 at a free port,
has headless Chromium render the Scalars, Graphs and Images dashboards into PNGs, and stops both; it also
draws the run's film strip (:mod:`experiments.episodes.film_strip`). The run it trains records its episodes
(``--record-every 10``), which changes none of its numbers.

With ``--scopes`` it draws one picture per graph scope instead, for the page that puts the essay next to the
code. TensorBoard's Graphs dashboard cannot be told by its URL to open one scope (the URL selects a run, no
node), so each scope becomes a small graph of its own: the scope's ops with the scope's prefix removed (so
they are drawn opened, at the top level) and, drawn closed under their own scope names, the ops outside it
that feed it. Each small graph is written as a run named after its scope and shown with ``#graphs&run=``;
nothing is trained, the graph is the one ``build_graph`` makes from the preset's config (the one a run of it
writes), with ``baseline=optimal`` for the ``baseline`` scope. Its TensorBoard lets an op's label run to its
full name and spaces the nodes of a row so that the labels do not overlap (:data:`GRAPH_LAYOUT`).

    python -m experiments.screenshots                     # writes docs/images/tensorboard-*.png
    python -m experiments.screenshots --scopes all        # writes docs/images/graph-<scope>.png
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
from experiments.cli import stopping
from experiments.cli.arguments import ArgumentParser, display_path

STOPPED = "interrupted; the pictures written so far are kept"
"""What a stop by signal says."""
PROG = "python -m experiments.screenshots"

PAGES = {
    # file name -> the dashboard's URL fragment
    "tensorboard-scalars.png": "#scalars&tagFilter=returns%2Faverage%7Closs%2Fpseudo_loss%7Cpolicy%2Fentropy"
                               "%7Cepisodes%2Flength_average&_smoothingWeight=0",
    "tensorboard-graph.png": "#graphs",
    "tensorboard-images.png": "#images",
}
"""What is shot: the scalars (the Time Series dashboard, TensorBoard's default), the graph and the recorded
episodes (the Images dashboard; a run without recordings is not shot there)."""
RECORD_EVERY = "10"
"""The trained run records an episode every this many epochs (the same numbers as without)."""
FILM_STRIP = "film-strip-essay-cartpole.png"
"""The film strip of the run's recorded episodes (``python -m experiments.play RUN --film-strip``)."""

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars")

STARTUP_TIMEOUT = 120.0

SCOPES = {
    # scope -> the config changes whose graph has it (the preset essay-cartpole otherwise)
    "inputs": {},
    "policy": {},
    "sample_action": {},
    "loss": {},
    "baseline": {"baseline": "optimal"},
    "optimizer": {},
}
"""The scopes ``--scopes all`` draws, in build order."""

SCOPE_SIZE = "1200,800"
"""Window size of a scope's picture, before :func:`crop_to_graph` keeps the drawing only."""
SCOPE_SCALE = 2
"""Device pixels per CSS pixel of a scope's picture, so that its small labels stay legible: the page shows
each picture at half its width in pixels (``{ width=... }`` after the image, checked by the tests)."""
SCOPE_SIDEBAR, SCOPE_TITLE = 302, 114
"""CSS pixels of the Graphs dashboard's controls on the left and of its title bars at the top."""
MINIMAP = (340, 200)
"""CSS width and height of the minimap in the bottom right corner."""
MARGIN = 12
GRAPH_LAYOUT = {
    # what TensorBoard's page script says -> what the scopes' pictures are drawn with
    "op:{width:15,height:6,radius:3,labelOffset:-8,maxLabelWidth:30}":
        "op:{width:15,height:6,radius:3,labelOffset:-8,maxLabelWidth:80}",
    "graph:{meta:{nodeSep:5,rankSep:25,edgeSep:5}": "graph:{meta:{nodeSep:40,rankSep:25,edgeSep:5}",
}
"""The Graphs dashboard cuts an op's label to 30 units of its drawing (``CheckNu...``) and sets the nodes of
a row 5 units apart, so that neighbouring labels overlap (``Sum_1`` over ``mean_en...``): a scope's picture
is drawn by a TensorBoard whose page script (its assets, as ``tensorboard/main.py`` allows) lets a label take
80 units and keeps the nodes of a row 40 apart. The ops, their edges and TensorBoard's drawing are otherwise
as a user's TensorBoard shows them."""
SERVE_WITH_ASSETS = """import sys
from tensorboard import default, main_lib, program
assets = sys.argv.pop(1)
main_lib.global_init()
board = program.TensorBoard(plugins=default.get_plugins(), assets_zip_provider=lambda: open(assets, "rb"))
board.configure(sys.argv)
sys.exit(board.main())
"""
"""TensorBoard's own ``main``, with the assets (the web page) of a zip file given first."""


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Screenshots of TensorBoard's dashboards for the documentation.")
    p.add_argument("--run", metavar="RUN_DIR",
                   help="run folder to show (default: train preset essay-cartpole, seed 0, into a temporary folder)")
    p.add_argument("--out", default=os.path.join("docs", "images"), metavar="DIR",
                   help="folder for the PNGs (default: docs/images)")
    p.add_argument("--chromium", metavar="PATH", help="the Chromium executable (default: chromium on the PATH)")
    p.add_argument("--size", default="1400,900", metavar="W,H", help="window size in pixels (default: 1400,900)")
    p.add_argument("--budget", type=int, default=30000, metavar="MS",
                   help="virtual time Chromium gives each page to load and draw (default: 30000)")
    p.add_argument("--scopes", metavar="NAMES",
                   help="instead of the dashboards, one picture graph-<scope>.png per graph scope: 'all' ("
                        + ", ".join(SCOPES) + ") or a comma-separated list of them; nothing is trained")
    return p


def parse_scopes(text: str) -> list[str]:
    names = list(SCOPES) if text == "all" else [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in names if name not in SCOPES]
    if unknown or not names:
        raise UsageError(f"--scopes {text!r}: unknown scope {', '.join(unknown) or '(none given)'}; "
                         f"give 'all' or some of {', '.join(SCOPES)}")
    return names


def scope_graph_def(graph_def, scope: str):
    """The ops of ``scope`` without its prefix, and the ops that feed them from outside it (their inputs cut)."""
    from tensorflow.core.framework import graph_pb2

    prefix = scope + "/"
    inside = {node.name for node in graph_def.node if node.name.startswith(prefix)}
    if not inside:
        raise SystemExit(f"{PROG}: the graph has no scope {scope!r}")

    def source(name: str) -> str:
        return name.lstrip("^").split(":")[0]

    def renamed(name: str) -> str:
        if source(name) not in inside:
            return name
        control = "^" if name.startswith("^") else ""
        return control + name.lstrip("^")[len(prefix):]

    feeding = {source(i) for node in graph_def.node if node.name in inside for i in node.input} - inside
    clash = {name[len(prefix):] for name in inside} & feeding
    if clash:
        raise SystemExit(f"{PROG}: scope {scope!r}: ops {sorted(clash)} would have the same name as ops feeding it")
    small = graph_pb2.GraphDef()
    small.versions.CopyFrom(graph_def.versions)
    for node in graph_def.node:
        if node.name in inside:
            copy = small.node.add()
            copy.CopyFrom(node)
            copy.name = node.name[len(prefix):]
            del copy.input[:]
            copy.input.extend(renamed(i) for i in node.input)
        elif node.name in feeding:
            copy = small.node.add()
            copy.CopyFrom(node)
            del copy.input[:]
    return small


def write_scope_runs(logdir: str, scopes: list[str], preset: str = "essay-cartpole") -> None:
    """One log folder ``logdir/<scope>`` per scope, holding one run ``<scope>`` with that scope's small graph."""
    from tensorboard.compat.proto import event_pb2
    from tensorboard.summary.writer.event_file_writer import EventFileWriter

    from agents.reinforce import ReinforceAgent
    from blocs.envs import make_vector_env
    from experiments.presets import get_preset

    graphs = {}
    for scope in scopes:
        changes = tuple(sorted(SCOPES[scope].items()))
        if changes not in graphs:
            config = get_preset(preset).replace(**dict(changes))
            env = make_vector_env(config.env_id, 1)
            agent = ReinforceAgent(config, env.single_observation_space, env.single_action_space)
            graphs[changes] = agent.graph.as_graph_def()
            agent.session.close()
            env.close()
        writer = EventFileWriter(os.path.join(logdir, scope, scope))
        writer.add_event(event_pb2.Event(wall_time=time.time(), step=0,
                                         graph_def=scope_graph_def(graphs[changes], scope).SerializeToString()))
        writer.close()


def crop_to_graph(path: str) -> None:
    """Keep only the drawing: cut the dashboard's controls (left), its title bar (top) and the minimap (bottom
    right, painted over) off a picture, then the white around the graph, and store it as a palette PNG."""
    from PIL import Image, ImageChops, ImageDraw

    with Image.open(path) as image:
        picture = image.convert("RGB")
    width, height = picture.size
    k = SCOPE_SCALE
    ImageDraw.Draw(picture).rectangle((width - k * MINIMAP[0], height - k * MINIMAP[1], width, height),
                                      fill="white")
    picture = picture.crop((k * SCOPE_SIDEBAR, k * SCOPE_TITLE, width, height))
    box = ImageChops.difference(picture, Image.new("RGB", picture.size, "white")).getbbox()
    if box is not None:
        left, top, right, bottom = box
        margin = k * MARGIN
        picture = picture.crop((max(left - margin, 0), max(top - margin, 0), min(right + margin, picture.width),
                                min(bottom + margin, picture.height)))
    picture.quantize(colors=64).save(path, optimize=True)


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
           "--record-every", RECORD_EVERY, "--logdir", logdir, "--run-name", "seed0"]
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"{PROG}: training failed:\n{result.stderr[-2000:]}")
    return os.path.join(logdir, "essay-cartpole", "seed0")


def graph_layout_assets(folder: str) -> str:
    """A copy of TensorBoard's assets in ``folder`` whose page script draws with :data:`GRAPH_LAYOUT`."""
    import zipfile

    import tensorboard

    source = os.path.join(os.path.dirname(tensorboard.__file__), "webfiles.zip")
    out = os.path.join(folder, "webfiles.zip")
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "index.js":
                script = data.decode("utf-8")
                missing = [said for said in GRAPH_LAYOUT if script.count(said) != 1]
                if missing:
                    raise SystemExit(f"{PROG}: TensorBoard {tensorboard.__version__}'s page script does not say "
                                     f"{missing[0]!r} once; GRAPH_LAYOUT needs updating for this version")
                for said, drawn in GRAPH_LAYOUT.items():
                    script = script.replace(said, drawn)
                data = script.encode("utf-8")
            zout.writestr(item, data)
    return out


def serve(logdir: str, port: int, assets: str | None = None) -> subprocess.Popen:
    """TensorBoard on 127.0.0.1:``port``, returned once it answers and has loaded the run; with ``assets``,
    the web page of that zip file (:func:`graph_layout_assets`)."""
    # Started in the log folder's parent with a relative --logdir: the page shows "tb_logs", no temporary path.
    parent, name = os.path.split(os.path.abspath(logdir))
    program = ["-m", "tensorboard.main"] if assets is None else ["-c", SERVE_WITH_ASSETS, os.path.abspath(assets)]
    proc = subprocess.Popen([sys.executable, *program, "--logdir", name, "--host", "127.0.0.1",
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


def shoot(chromium: str, url: str, out: str, size: str, budget_ms: int, scale: int = 1) -> None:
    """One page into ``out`` (PNG), with a fresh browser profile that is removed afterwards; ``scale`` device
    pixels per CSS pixel."""
    with tempfile.TemporaryDirectory(prefix="chromium-profile-") as profile:
        cmd = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={size}",
               f"--virtual-time-budget={budget_ms}", f"--screenshot={out}",
               *([f"--force-device-scale-factor={scale}"] if scale != 1 else []), url]
        result = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    if result.returncode != 0 or not os.path.isfile(out):
        raise SystemExit(f"{PROG}: Chromium failed on {url} (exit {result.returncode}):\n{result.stderr[-2000:]}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    scopes = parse_scopes(args.scopes) if args.scopes is not None else None
    if scopes is not None and args.run is not None:
        raise UsageError("--scopes draws the preset's graph and takes no --run; give one of them")
    chromium = find_chromium(args.chromium)
    if args.run is not None and not os.path.isdir(args.run):
        raise UsageError(f"--run {args.run!r} is not a folder; give a run folder such as tb_logs/essay-cartpole/<run>")
    os.makedirs(args.out, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="screenshots-") as tmp:
        if scopes is not None:
            return shoot_scopes(chromium, scopes, tmp, args.out, args.budget)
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
        from experiments.episodes.film_strip import recorded_epochs, write_film_strip

        recorded = bool(recorded_epochs(run)[0])
        port = free_port()
        proc = serve(logdir, port)
        try:
            for name, fragment in PAGES.items():
                if name == "tensorboard-images.png" and not recorded:
                    continue
                out = os.path.join(args.out, name)
                shoot(chromium, f"http://127.0.0.1:{port}/{fragment}", out, args.size, args.budget)
                print(f"wrote {display_path(out)}")
        finally:
            stop(proc)
        if recorded:
            write_film_strip(run, os.path.join(args.out, FILM_STRIP))
            print(f"wrote {display_path(os.path.join(args.out, FILM_STRIP))}")
    return 0


def shoot_scopes(chromium: str, scopes: list[str], tmp: str, out_dir: str, budget_ms: int) -> int:
    """One TensorBoard per scope, serving that scope's run alone: the dashboard shows the first run it lists,
    and its URL's ``run`` is not reliably applied before the page is drawn."""
    write_scope_runs(tmp, scopes)
    assets = graph_layout_assets(tmp)
    for scope in scopes:
        logdir = os.path.join(tmp, scope)
        port = free_port()
        proc = serve(logdir, port, assets)
        try:
            out = os.path.join(out_dir, f"graph-{scope}.png")
            shoot(chromium, f"http://127.0.0.1:{port}/#graphs&run={scope}", out, SCOPE_SIZE, budget_ms, SCOPE_SCALE)
        finally:
            stop(proc)
        crop_to_graph(out)
        print(f"wrote {display_path(out)}")
    return 0


def entry(argv: list[str] | None = None) -> int:
    """The command, ending in one line when a signal stops it (:mod:`experiments.cli.stopping`)."""
    return stopping.entry(main, argv, PROG, STOPPED)


if __name__ == "__main__":
    sys.exit(entry())
