"""Packaging for reinforce-blocs: REINFORCE as TF1-style graphs on gymnasium."""
from pathlib import Path

from setuptools import find_packages, setup

HERE = Path(__file__).resolve().parent


CONSOLE_SCRIPTS = [
    # reinforce-<tool> runs python -m experiments.<tool>; the same tools as experiments/cli/tools.py's table,
    # which a test holds this list to.
    f"reinforce-{tool}=experiments.cli.console:{tool}"
    for tool in ("train", "play", "sweep", "plot", "variance", "bisect", "benchmark", "reproduce", "screenshots",
                 "doctor")
]

DOCS = [
    "mkdocs>=1.6,<2",
    "mkdocs-material>=9.5",
    "mkdocstrings[python]>=0.26",
    "mkdocs-autorefs>=1.2",  # resolve_closest: a function rendered on two pages is linked on its own page
    "pymdown-extensions>=10",
    # KaTeX's command-line program ships inside this wheel: docs_hooks/math.py renders the pages' math to
    # MathML when the site is built, with nothing fetched then and no math script in the pages.
    "markdown-katex>=202406",
]

setup(
    name="reinforce-blocs",
    version="0.1.0",
    description="REINFORCE (basic policy gradient) as tf.compat.v1 graphs on gymnasium environments",
    long_description=(HERE / "README.md").read_text(encoding="utf-8"),
    long_description_content_type="text/markdown",
    packages=find_packages(include=["blocs", "blocs.*", "agents", "agents.*", "experiments", "experiments.*"]),
    # reinforce-<tool> on the environment's PATH: the same as python -m experiments.<tool>.
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
    python_requires=">=3.10",
    install_requires=[
        "tensorflow>=2.16,<2.22",
        "gymnasium[classic-control]>=1.0,<2",
        "numpy>=1.24",
        "tensorboard>=2.16",
        "tqdm>=4.60",
        "matplotlib>=3.7",
        "imageio>=2.9",  # GIF recordings of a trained agent (experiments.play --record)
        "pillow>=9",  # frame scaling and captions of those recordings
    ],
    extras_require={
        # Sweeps on a Ray cluster (python -m experiments.sweep --backend ray).
        "ray": [
            "ray[tune]>=2.9",
        ],
        # Environments beyond classic control, named after gymnasium's own extras.
        "box2d": ["gymnasium[box2d]>=1.0,<2"],
        "mujoco": ["gymnasium[mujoco]>=1.0,<2"],
        # The documentation site (make docs): MkDocs with Material, math and the API reference from docstrings.
        "docs": DOCS,
        "dev": [
            "pytest>=7",
            "pytest-xdist>=3.5",  # make test runs the suite on two workers
            "ruff>=0.5",  # make lint
            "psutil>=5.9",  # the tests' check that a Ray sweep listens on loopback only
            "ray[tune]>=2.9",
            "gymnasium[box2d,mujoco]>=1.0,<2",
            *DOCS,
        ],
        # MP4 recordings (experiments.play --record OUT.mp4) are encoded by moviepy.
        "video": [
            "moviepy>=1.0",
        ],
    },
)
